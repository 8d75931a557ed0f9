#include "host/daemon_gpio.hpp"

#include <fmt/format.h>

namespace trunnion::host {

bool DaemonGpio::open(const profile::Gpio& gpio, bool simulate, boost::asio::io_context& io,
                      hal::Clock& clock, Callbacks callbacks, std::string& error,
                      drivers::GpioChips::Opener opener) {
  gpio_ = gpio;
  if (!gpio.estop && !gpio.filament_runout && !gpio.psu && !gpio.board_reset) return true;
  if (!opener && simulate) {
    opener = [this, &io](const std::string& name) -> std::unique_ptr<hal::GpioChip> {
      auto chip = std::make_unique<hal::SimulatedGpioChip>(io, name);
      // The switch and the sensor start released (filament present); posted before the
      // inputs' own first look, so that look sees it.
      for (const auto* line : {&gpio_.estop, &gpio_.filament_runout}) {
        if (*line && (*line)->chip == name) chip->set_level((*line)->line, (*line)->active_low);
      }
      simulated_.emplace(name, *chip);
      return chip;
    };
  } else if (!opener) {
    opener = drivers::gpiod_opener(io);
  }
  chips_ = std::make_unique<drivers::GpioChips>(std::move(opener));
  try {
    devices_ = drivers::open_gpio_devices(
        gpio, *chips_, clock,
        {std::move(callbacks.on_emergency_stop), std::move(callbacks.on_filament_runout)});
  } catch (const std::exception& e) {
    error = e.what();
    return false;
  }
  const auto name = [&](const char* device, const std::optional<profile::GpioLine>& line) {
    if (line) {
      names_[device] = fmt::format("{} line {}{}", line->chip, line->line,
                                   line->active_low ? " (active low)" : "");
    }
  };
  name("estop", gpio.estop);
  name("filament_runout", gpio.filament_runout);
  name("psu", gpio.psu);
  name("board_reset", gpio.board_reset);
  return true;
}

bool DaemonGpio::trip(const std::string& device, bool active, std::string& error) {
  const std::optional<profile::GpioLine>* line = nullptr;
  if (device == "estop") line = &gpio_.estop;
  if (device == "filament_runout") line = &gpio_.filament_runout;
  if (!line) {
    error = fmt::format("'{}' is not an input: estop or filament_runout", device);
    return false;
  }
  if (!*line) {
    error = fmt::format("the profile has no gpio.{}", device);
    return false;
  }
  const auto chip = simulated_.find((*line)->chip);
  if (chip == simulated_.end()) {
    error = "only a simulated chip (serve --simulate) is tripped from the API";
    return false;
  }
  chip->second.set_level((*line)->line, active != (*line)->active_low);
  return true;
}

void DaemonGpio::power(bool on) {
  if (devices_.psu) devices_.psu->set(on);
}

}  // namespace trunnion::host
