#include "hal/sim_gpio.hpp"

#include <fmt/format.h>

#include <boost/asio/post.hpp>
#include <cerrno>
#include <system_error>

namespace trunnion::hal {

struct SimulatedGpioChip::State {
  struct Line {
    bool high = false;
    bool requested = false;
    bool active_low = false;
    GpioEdgeHandler handler;  // inputs only
  };
  boost::asio::io_context& io;
  std::string name;
  std::vector<Line> lines;
  std::vector<SimulatedGpioTransition> transitions;

  Line& claim(const GpioRequest& request) {
    if (request.offset >= lines.size()) {
      throw std::system_error(EINVAL, std::generic_category(),
                              fmt::format("{} line {}: the chip has lines 0 to {}", name,
                                          request.offset, lines.size() - 1));
    }
    Line& line = lines[request.offset];
    if (line.requested) {
      throw std::system_error(EBUSY, std::generic_category(),
                              fmt::format("{} line {}: already requested", name, request.offset));
    }
    line.requested = true;
    line.active_low = request.active_low;
    return line;
  }
};

namespace {

using State = SimulatedGpioChip::State;

class SimulatedInput final : public GpioInput {
 public:
  SimulatedInput(std::shared_ptr<State> state, unsigned offset)
      : state_(std::move(state)), offset_(offset) {}
  ~SimulatedInput() override {
    State::Line& line = state_->lines[offset_];
    line.requested = false;
    line.handler = nullptr;
  }
  boost::asio::any_io_executor executor() override { return state_->io.get_executor(); }
  bool value() override {
    const State::Line& line = state_->lines[offset_];
    return line.high != line.active_low;
  }
  void on_edge(GpioEdgeHandler handler) override {
    state_->lines[offset_].handler = std::move(handler);
  }
  std::string name() const override { return fmt::format("{} line {}", state_->name, offset_); }

 private:
  std::shared_ptr<State> state_;
  unsigned offset_;
};

class SimulatedOutput final : public GpioOutput {
 public:
  SimulatedOutput(std::shared_ptr<State> state, unsigned offset, bool initial)
      : state_(std::move(state)), offset_(offset) {
    State::Line& line = state_->lines[offset_];
    line.high = initial != line.active_low;
    state_->transitions.push_back({offset_, line.high, monotonic_ns()});
  }
  ~SimulatedOutput() override { state_->lines[offset_].requested = false; }
  void set(bool active) override {
    State::Line& line = state_->lines[offset_];
    const bool high = active != line.active_low;
    if (high == line.high) return;
    line.high = high;
    state_->transitions.push_back({offset_, high, monotonic_ns()});
  }
  bool value() const override {
    const State::Line& line = state_->lines[offset_];
    return line.high != line.active_low;
  }
  std::string name() const override { return fmt::format("{} line {}", state_->name, offset_); }

 private:
  std::shared_ptr<State> state_;
  unsigned offset_;
};

}  // namespace

SimulatedGpioChip::SimulatedGpioChip(boost::asio::io_context& io, std::string name, unsigned lines)
    : state_(std::make_shared<State>(State{io, std::move(name), {}, {}})) {
  state_->lines.resize(lines);
}

std::unique_ptr<GpioInput> SimulatedGpioChip::request_input(const GpioRequest& request) {
  state_->claim(request);
  return std::make_unique<SimulatedInput>(state_, request.offset);
}

std::unique_ptr<GpioOutput> SimulatedGpioChip::request_output(const GpioRequest& request,
                                                              bool initial) {
  state_->claim(request);
  return std::make_unique<SimulatedOutput>(state_, request.offset, initial);
}

std::string SimulatedGpioChip::name() const {
  return state_->name;
}

void SimulatedGpioChip::set_level(unsigned offset, bool high) {
  const std::int64_t stamp = monotonic_ns();
  boost::asio::post(state_->io, [state = state_, offset, high, stamp] {
    if (offset >= state->lines.size()) return;
    State::Line& line = state->lines[offset];
    if (line.high == high) return;
    line.high = high;
    if (line.requested && line.handler) {
      // Copied: the handler may release the line, which clears it.
      const GpioEdgeHandler handler = line.handler;
      handler(GpioEdge{high != line.active_low, stamp});
    }
  });
}

bool SimulatedGpioChip::level(unsigned offset) const {
  return offset < state_->lines.size() && state_->lines[offset].high;
}

bool SimulatedGpioChip::requested(unsigned offset) const {
  return offset < state_->lines.size() && state_->lines[offset].requested;
}

const std::vector<SimulatedGpioTransition>& SimulatedGpioChip::output_transitions() const {
  return state_->transitions;
}

}  // namespace trunnion::hal
