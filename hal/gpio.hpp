// GPIO lines beside the byte streams: an input whose edges arrive as events on the asio
// loop, and an output that is set. Two backends with the same interface: the kernel's GPIO
// character device through libgpiod 1.6 (gpiod_chip.hpp) and a simulated chip that tests
// drive (sim_gpio.hpp). Values are logical: with active_low a line is active when low.
//
// Contract:
// - Edge handlers run from the event loop, never inside the call that caused the edge, one
//   call per edge, in order, each with the value after the edge.
// - Requesting a line another request holds, or an offset the chip does not have, throws
//   std::system_error naming the chip and the line (EBUSY, EINVAL), as the kernel refuses.
// - Destroying a line releases it; no handler runs after that.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace trunnion::hal {

struct GpioEdge {
  bool active = false;            // the logical value after the edge
  std::int64_t timestamp_ns = 0;  // when it happened: the kernel's CLOCK_MONOTONIC stamp
};

using GpioEdgeHandler = std::function<void(const GpioEdge&)>;

class GpioInput {
 public:
  virtual ~GpioInput() = default;
  virtual boost::asio::any_io_executor executor() = 0;
  // The current logical value.
  virtual bool value() = 0;
  // Every later edge goes to `handler` (replacing any earlier one).
  virtual void on_edge(GpioEdgeHandler handler) = 0;
  // "gpiochip0 line 17", for messages.
  virtual std::string name() const = 0;
};

class GpioOutput {
 public:
  virtual ~GpioOutput() = default;
  virtual void set(bool active) = 0;
  virtual bool value() const = 0;
  virtual std::string name() const = 0;
};

struct GpioRequest {
  unsigned offset = 0;
  bool active_low = false;
  std::string consumer = "trunnion";  // shown by gpioinfo
};

class GpioChip {
 public:
  virtual ~GpioChip() = default;
  // An input reporting both edges.
  virtual std::unique_ptr<GpioInput> request_input(const GpioRequest& request) = 0;
  // An output, driven to `initial` (logical) at once.
  virtual std::unique_ptr<GpioOutput> request_output(const GpioRequest& request, bool initial) = 0;
  virtual std::string name() const = 0;
};

// Nanoseconds on CLOCK_MONOTONIC, the clock the kernel stamps GPIO events with.
std::int64_t monotonic_ns();

}  // namespace trunnion::hal
