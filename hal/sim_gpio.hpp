// A simulated GPIO chip with the interface of the real one (gpio.hpp): tests and benches set
// the level of an input line as a switch or sensor would, and read what outputs drive.
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <string>
#include <vector>

#include "hal/gpio.hpp"

namespace trunnion::hal {

struct SimulatedGpioTransition {
  unsigned offset = 0;
  bool high = false;  // the physical level after it
  std::int64_t timestamp_ns = 0;
};

class SimulatedGpioChip final : public GpioChip {
 public:
  SimulatedGpioChip(boost::asio::io_context& io, std::string name, unsigned lines = 32);
  // Another handle on the same chip: lines, levels and requests are shared, so a test keeps
  // one while the code under test owns another.
  SimulatedGpioChip(const SimulatedGpioChip&) = default;

  std::unique_ptr<GpioInput> request_input(const GpioRequest& request) override;
  std::unique_ptr<GpioOutput> request_output(const GpioRequest& request, bool initial) override;
  std::string name() const override;

  // The outside world drives line `offset` to a physical level (true: high). Safe from any
  // thread: the change happens on the loop, stamped now; a requested input sees an edge.
  void set_level(unsigned offset, bool high);
  // The physical level of a line (what an output drives, or what set_level last applied).
  bool level(unsigned offset) const;
  bool requested(unsigned offset) const;
  // Every change of an output's level, in order.
  const std::vector<SimulatedGpioTransition>& output_transitions() const;

  struct State;

 private:
  std::shared_ptr<State> state_;
};

}  // namespace trunnion::hal
