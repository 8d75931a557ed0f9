#include "drivers/gpio_devices.hpp"

#include <fmt/format.h>

#include <boost/asio/post.hpp>
#include <stdexcept>

#include "hal/gpiod_chip.hpp"

namespace trunnion::drivers {

EmergencyStopInput::EmergencyStopInput(std::unique_ptr<hal::GpioInput> line,
                                       std::function<void(const std::string&)> on_stop)
    : line_(std::move(line)), on_stop_(std::move(on_stop)) {
  line_->on_edge([this](const hal::GpioEdge& edge) {
    if (edge.active) trigger(edge.timestamp_ns);
  });
  if (line_->value()) {
    boost::asio::post(line_->executor(), [this, alive = alive_] {
      if (*alive && line_->value()) trigger(hal::monotonic_ns());
    });
  }
}

EmergencyStopInput::~EmergencyStopInput() {
  *alive_ = false;
}

void EmergencyStopInput::trigger(std::int64_t timestamp_ns) {
  if (triggered_) return;
  triggered_ = true;
  triggered_at_ns_ = timestamp_ns;
  reason_ = fmt::format("emergency stop input {} active", line_->name());
  if (on_stop_) on_stop_(reason_);
}

bool EmergencyStopInput::rearm() {
  if (line_->value()) return false;
  triggered_ = false;
  reason_.clear();
  return true;
}

FilamentRunoutInput::FilamentRunoutInput(std::unique_ptr<hal::GpioInput> line, hal::Clock& clock,
                                         std::function<void(const std::string&)> on_runout,
                                         hal::Seconds debounce_s)
    : line_(std::move(line)),
      clock_(clock),
      on_runout_(std::move(on_runout)),
      debounce_s_(debounce_s) {
  line_->on_edge([this](const hal::GpioEdge& e) { edge(e.active); });
  if (line_->value()) edge(true);  // no filament at start: reported after the debounce time
}

FilamentRunoutInput::~FilamentRunoutInput() {
  if (timer_) clock_.cancel(*timer_);
}

void FilamentRunoutInput::edge(bool active) {
  active_ = active;
  if (timer_) clock_.cancel(*timer_);
  timer_ = clock_.call_at(clock_.now() + debounce_s_, [this] {
    timer_.reset();
    settled();
  });
}

void FilamentRunoutInput::settled() {
  if (active_ == reported_) return;
  reported_ = active_;
  if (!reported_) return;
  ++runouts_;
  if (on_runout_) on_runout_(fmt::format("filament runout on {}", line_->name()));
}

BoardResetOutput::BoardResetOutput(std::unique_ptr<hal::GpioOutput> line, hal::Clock& clock,
                                   hal::Seconds pulse_s)
    : line_(std::move(line)), clock_(clock), pulse_s_(pulse_s) {
  line_->set(false);
}

BoardResetOutput::~BoardResetOutput() {
  if (!timer_) return;
  clock_.cancel(*timer_);
  line_->set(false);  // never leave the board held in reset
}

bool BoardResetOutput::pulse(std::function<void()> done) {
  if (timer_) return false;
  line_->set(true);
  done_ = std::move(done);
  timer_ = clock_.call_at(clock_.now() + pulse_s_, [this] {
    timer_.reset();
    line_->set(false);
    const std::function<void()> done_now = std::move(done_);
    done_ = nullptr;
    if (done_now) done_now();
  });
  return true;
}

hal::GpioChip& GpioChips::chip(const std::string& name) {
  auto found = chips_.find(name);
  if (found == chips_.end()) found = chips_.emplace(name, opener_(name)).first;
  return *found->second;
}

GpioChips::Opener gpiod_opener(boost::asio::io_context& io) {
  return [&io](const std::string& name) { return std::make_unique<hal::GpiodChip>(io, name); };
}

namespace {

template <typename Request>
auto request_line(const char* device, const profile::GpioLine& line, GpioChips& chips,
                  Request request) {
  try {
    hal::GpioRequest r;
    r.offset = line.line;
    r.active_low = line.active_low;
    r.consumer = std::string("trunnion ") + device;
    return request(chips.chip(line.chip), r);
  } catch (const std::exception& e) {
    throw std::runtime_error(fmt::format("gpio.{}: {}", device, e.what()));
  }
}

}  // namespace

GpioDevices open_gpio_devices(const profile::Gpio& gpio, GpioChips& chips, hal::Clock& clock,
                              GpioCallbacks callbacks) {
  const auto input = [](hal::GpioChip& chip, const hal::GpioRequest& r) {
    return chip.request_input(r);
  };
  const auto output = [](hal::GpioChip& chip, const hal::GpioRequest& r) {
    return chip.request_output(r, false);
  };
  GpioDevices devices;
  if (gpio.estop) {
    devices.estop = std::make_unique<EmergencyStopInput>(
        request_line("estop", *gpio.estop, chips, input), std::move(callbacks.on_emergency_stop));
  }
  if (gpio.filament_runout) {
    devices.filament_runout = std::make_unique<FilamentRunoutInput>(
        request_line("filament_runout", *gpio.filament_runout, chips, input), clock,
        std::move(callbacks.on_filament_runout));
  }
  if (gpio.board_reset) {
    devices.board_reset = std::make_unique<BoardResetOutput>(
        request_line("board_reset", *gpio.board_reset, chips, output), clock);
  }
  if (gpio.psu) {
    devices.psu = std::make_unique<PsuRelay>(request_line("psu", *gpio.psu, chips, output));
  }
  return devices;
}

}  // namespace trunnion::drivers
