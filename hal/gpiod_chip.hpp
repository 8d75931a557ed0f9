// A GPIO chip of the kernel's character device through libgpiod 1.6 (Debian 12's libgpiod2):
// gpiod_chip_open_lookup() takes a name (gpiochip0), a path (/dev/gpiochip0), a label or a
// number. An input is requested for both edges; its event descriptor waits under
// asio::posix::stream_descriptor and each readiness drains the events with
// gpiod_line_event_read_multiple(). Not exercised by the tests: the container has neither
// /dev/gpiochip* nor the gpio-sim module (docs/links.md).
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <string>

#include "hal/gpio.hpp"

struct gpiod_chip;

namespace trunnion::hal {

class GpiodChip final : public GpioChip {
 public:
  // Throws std::system_error when the chip cannot be opened.
  GpiodChip(boost::asio::io_context& io, const std::string& name);
  ~GpiodChip() override;
  GpiodChip(const GpiodChip&) = delete;
  GpiodChip& operator=(const GpiodChip&) = delete;

  // Lines must be released (destroyed) before the chip.
  std::unique_ptr<GpioInput> request_input(const GpioRequest& request) override;
  std::unique_ptr<GpioOutput> request_output(const GpioRequest& request, bool initial) override;
  std::string name() const override { return name_; }

 private:
  boost::asio::io_context& io_;
  std::string name_;
  gpiod_chip* chip_;
};

}  // namespace trunnion::hal
