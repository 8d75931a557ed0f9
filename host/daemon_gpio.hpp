// The profile's GPIO devices as `trunnion serve` (and `print`) use them: the e-stop input,
// the filament runout sensor and the PSU relay, on the kernel's chips through libgpiod or,
// under --simulate, on simulated chips that the API's gpio.trip drives (docs/operator.md,
// "GPIO").
#pragma once

#include <boost/asio/io_context.hpp>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "drivers/gpio_devices.hpp"
#include "hal/sim_gpio.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::host {

class DaemonGpio {
 public:
  struct Callbacks {
    std::function<void(const std::string& reason)> on_emergency_stop;
    std::function<void(const std::string& reason)> on_filament_runout;
  };
  // Requests the lines `gpio` names; false with `error` ("gpio.estop: gpiochip0 line 17: ...")
  // when one cannot be had. Nothing named: true, and nothing is opened.
  // `opener`, when given, opens the chips instead (a bench's simulated chips).
  bool open(const profile::Gpio& gpio, bool simulate, boost::asio::io_context& io,
            hal::Clock& clock, Callbacks callbacks, std::string& error,
            drivers::GpioChips::Opener opener = {});

  // Simulated chips only: drives the input `device` ("estop", "filament_runout") to active
  // or inactive, as the switch or sensor would. False with `error` otherwise.
  bool trip(const std::string& device, bool active, std::string& error);
  // The PSU relay, when the profile has one.
  void power(bool on);
  bool has_psu() const { return devices_.psu != nullptr; }
  // An e-stop input still latched; rearm() clears it once released (false while active).
  bool estop_latched() const { return devices_.estop && devices_.estop->triggered(); }
  bool rearm() { return !devices_.estop || devices_.estop->rearm(); }
  // What is open, for `status`: {"estop": "gpiochip0 line 17", ...}.
  std::map<std::string, std::string> lines() const { return names_; }

 private:
  profile::Gpio gpio_;
  std::map<std::string, hal::SimulatedGpioChip> simulated_;  // handles on the chips opened
  std::map<std::string, std::string> names_;
  std::unique_ptr<drivers::GpioChips> chips_;
  drivers::GpioDevices devices_;  // after chips_: released first
};

}  // namespace trunnion::host
