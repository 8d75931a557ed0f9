// The machine's GPIO devices over hal GPIO lines, each a small class with callbacks so the
// host decides what they do to a job (docs/links.md, "GPIO devices"):
// - EmergencyStopInput: the line becomes active (or is active when requested) → latched,
//   the callback runs once with the reason; wire it to StreamSession::emergency_stop(),
//   which puts M112 on the wire ahead of every queued line and stops the streamer.
// - FilamentRunoutInput: active for a debounce time → the pause callback, once per runout.
// - BoardResetOutput: pulses the board's reset line for a set time.
// - PsuRelay: switches the power supply; off when requested.
// open_gpio_devices() requests the lines a machine profile's `gpio:` names.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "hal/clock.hpp"
#include "hal/gpio.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::drivers {

class EmergencyStopInput {
 public:
  // `on_stop` runs from the event loop, once, with "emergency stop input <line> active".
  // A line already active when requested triggers at once (posted, not in the constructor).
  EmergencyStopInput(std::unique_ptr<hal::GpioInput> line,
                     std::function<void(const std::string& reason)> on_stop);
  ~EmergencyStopInput();
  EmergencyStopInput(const EmergencyStopInput&) = delete;
  EmergencyStopInput& operator=(const EmergencyStopInput&) = delete;

  bool triggered() const { return triggered_; }
  const std::string& reason() const { return reason_; }
  // The kernel's stamp of the edge that triggered it (CLOCK_MONOTONIC ns), for latency.
  std::int64_t triggered_at_ns() const { return triggered_at_ns_; }
  // Clears the latch once the line is released; false (still latched) while it is active.
  bool rearm();

 private:
  void trigger(std::int64_t timestamp_ns);

  std::unique_ptr<hal::GpioInput> line_;
  std::function<void(const std::string&)> on_stop_;
  bool triggered_ = false;
  std::string reason_;
  std::int64_t triggered_at_ns_ = 0;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

class FilamentRunoutInput {
 public:
  // `on_runout` runs once per runout: the line active for `debounce_s` without a break.
  // Active again after being inactive for `debounce_s` counts as a new runout.
  FilamentRunoutInput(std::unique_ptr<hal::GpioInput> line, hal::Clock& clock,
                      std::function<void(const std::string& reason)> on_runout,
                      hal::Seconds debounce_s = 0.05);
  ~FilamentRunoutInput();
  FilamentRunoutInput(const FilamentRunoutInput&) = delete;
  FilamentRunoutInput& operator=(const FilamentRunoutInput&) = delete;

  // True while a debounced runout stands (filament absent).
  bool runout() const { return reported_; }
  std::uint64_t runouts() const { return runouts_; }

 private:
  void edge(bool active);
  void settled();

  std::unique_ptr<hal::GpioInput> line_;
  hal::Clock& clock_;
  std::function<void(const std::string&)> on_runout_;
  hal::Seconds debounce_s_;
  bool active_ = false;    // the last value seen
  bool reported_ = false;  // the debounced state
  std::uint64_t runouts_ = 0;
  std::optional<hal::TimerId> timer_;
};

class BoardResetOutput {
 public:
  // Requested inactive. `pulse_s`: how long reset is held active (Marlin boards reset on
  // a pulse of a few µs; 0.1 s leaves room for an RC filter on the line).
  BoardResetOutput(std::unique_ptr<hal::GpioOutput> line, hal::Clock& clock,
                   hal::Seconds pulse_s = 0.1);
  ~BoardResetOutput();
  BoardResetOutput(const BoardResetOutput&) = delete;
  BoardResetOutput& operator=(const BoardResetOutput&) = delete;

  // Drives the line active, then inactive after the pulse, then calls `done` (optional).
  // False (nothing done) while a pulse is in progress.
  bool pulse(std::function<void()> done = {});
  bool pulsing() const { return timer_.has_value(); }

 private:
  std::unique_ptr<hal::GpioOutput> line_;
  hal::Clock& clock_;
  hal::Seconds pulse_s_;
  std::optional<hal::TimerId> timer_;
  std::function<void()> done_;
};

class PsuRelay {
 public:
  // Requested off: the host that owns the relay decides when the machine has power.
  explicit PsuRelay(std::unique_ptr<hal::GpioOutput> line) : line_(std::move(line)) {}
  void set(bool on) { line_->set(on); }
  bool on() const { return line_->value(); }

 private:
  std::unique_ptr<hal::GpioOutput> line_;
};

// Chips by the name a profile gives, each opened once.
class GpioChips {
 public:
  using Opener = std::function<std::unique_ptr<hal::GpioChip>(const std::string& name)>;
  explicit GpioChips(Opener opener) : opener_(std::move(opener)) {}
  hal::GpioChip& chip(const std::string& name);

 private:
  Opener opener_;
  std::map<std::string, std::unique_ptr<hal::GpioChip>> chips_;
};

// The real chips through libgpiod.
GpioChips::Opener gpiod_opener(boost::asio::io_context& io);

struct GpioCallbacks {
  std::function<void(const std::string& reason)> on_emergency_stop;
  std::function<void(const std::string& reason)> on_filament_runout;
};

// Declared after `chips` by the owner, so the lines go before their chips.
struct GpioDevices {
  std::unique_ptr<EmergencyStopInput> estop;
  std::unique_ptr<FilamentRunoutInput> filament_runout;
  std::unique_ptr<BoardResetOutput> board_reset;
  std::unique_ptr<PsuRelay> psu;
};

// Requests every line the profile's `gpio:` names. Throws std::runtime_error
// "gpio.estop: gpiochip0 line 17: Device or resource busy" when a line cannot be had.
GpioDevices open_gpio_devices(const profile::Gpio& gpio, GpioChips& chips, hal::Clock& clock,
                              GpioCallbacks callbacks);

}  // namespace trunnion::drivers
