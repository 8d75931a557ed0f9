#include "hal/sim_link.hpp"

#include <algorithm>
#include <boost/asio/error.hpp>
#include <boost/asio/post.hpp>
#include <cstring>
#include <deque>
#include <optional>
#include <vector>

namespace trunnion::hal {
namespace {

// Bytes are delivered in pieces of this size, each when its last byte has arrived: fine
// enough that a line arrives over its real duration, coarse enough to keep events few.
constexpr std::size_t kDeliveryChunk = 16;

}  // namespace

class SimulatedEnd;

struct SimulatedLink::State {
  boost::asio::io_context& io;
  Clock& clock;
  Seconds byte_time;
  SimulatedEnd* ends[2] = {nullptr, nullptr};
  std::uint64_t bytes_sent[2] = {0, 0};
  State(boost::asio::io_context& io_context, Clock& c, Seconds t)
      : io(io_context), clock(c), byte_time(t) {}
};

class SimulatedEnd final : public ByteStream {
 public:
  SimulatedEnd(std::shared_ptr<SimulatedLink::State> state, int side)
      : state_(std::move(state)), side_(side) {}

  boost::asio::any_io_executor executor() override { return state_->io.get_executor(); }

  void async_read_some(std::span<std::uint8_t> buffer, IoHandler handler) override {
    if (!open_) {
      post(std::move(handler), boost::asio::error::operation_aborted, 0);
      return;
    }
    pending_read_ = PendingRead{buffer, std::move(handler)};
    serve_read();
  }

  void async_write(std::span<const std::uint8_t> bytes, IoHandler handler) override {
    if (!open_) {
      post(std::move(handler), boost::asio::error::operation_aborted, 0);
      return;
    }
    if (!peer_alive()) {
      post(std::move(handler), boost::asio::error::eof, 0);
      return;
    }
    SimulatedLink::State& s = *state_;
    const Seconds start = std::max(s.clock.now(), wire_free_at_);
    std::weak_ptr<SimulatedLink::State> weak = state_;
    const int peer = 1 - side_;
    for (std::size_t offset = 0; offset < bytes.size(); offset += kDeliveryChunk) {
      const std::size_t length = std::min(kDeliveryChunk, bytes.size() - offset);
      std::vector<std::uint8_t> chunk(bytes.begin() + static_cast<std::ptrdiff_t>(offset),
                                      bytes.begin() + static_cast<std::ptrdiff_t>(offset + length));
      const Seconds arrival = start + static_cast<double>(offset + length) * s.byte_time;
      s.clock.call_at(arrival, [weak, peer, chunk = std::move(chunk)] {
        auto state = weak.lock();
        if (state && state->ends[peer]) state->ends[peer]->deliver(chunk);
      });
    }
    s.bytes_sent[side_] += bytes.size();
    wire_free_at_ = start + static_cast<double>(bytes.size()) * s.byte_time;
    const std::size_t count = bytes.size();
    s.clock.call_at(wire_free_at_, [weak, side = side_, count, handler = std::move(handler)] {
      auto state = weak.lock();
      if (!state || !state->ends[side]) return;
      state->ends[side]->post(handler, {}, count);
    });
  }

  void close() override {
    if (!open_) return;
    open_ = false;
    if (pending_read_) {
      IoHandler handler = std::move(pending_read_->handler);
      pending_read_.reset();
      post(std::move(handler), boost::asio::error::operation_aborted, 0);
    }
    if (peer_alive()) state_->ends[1 - side_]->peer_closed();
  }

  bool is_open() const override { return open_; }

  ~SimulatedEnd() override { state_->ends[side_] = nullptr; }

  void deliver(const std::vector<std::uint8_t>& bytes) {
    if (!open_) return;
    received_.insert(received_.end(), bytes.begin(), bytes.end());
    serve_read();
  }

  void peer_closed() {
    peer_gone_ = true;
    serve_read();
    boost::asio::post(state_->io,
                      [weak = std::weak_ptr<SimulatedLink::State>(state_), side = side_] {
                        auto state = weak.lock();
                        if (state && state->ends[side]) state->ends[side]->report_disconnect();
                      });
  }

  void post(IoHandler handler, boost::system::error_code ec, std::size_t n) {
    boost::asio::post(state_->io, [handler = std::move(handler), ec, n] { handler(ec, n); });
  }

 private:
  struct PendingRead {
    std::span<std::uint8_t> buffer;
    IoHandler handler;
  };

  bool peer_alive() const {
    const SimulatedEnd* peer = state_->ends[1 - side_];
    return !peer_gone_ && peer && peer->open_;
  }

  void serve_read() {
    if (!pending_read_) return;
    if (!received_.empty()) {
      const std::size_t n = std::min(received_.size(), pending_read_->buffer.size());
      std::copy_n(received_.begin(), n, pending_read_->buffer.begin());
      received_.erase(received_.begin(), received_.begin() + static_cast<std::ptrdiff_t>(n));
      IoHandler handler = std::move(pending_read_->handler);
      pending_read_.reset();
      post(std::move(handler), {}, n);
    } else if (peer_gone_) {
      IoHandler handler = std::move(pending_read_->handler);
      pending_read_.reset();
      post(std::move(handler), boost::asio::error::eof, 0);
    }
  }

  std::shared_ptr<SimulatedLink::State> state_;
  int side_;
  bool open_ = true;
  bool peer_gone_ = false;
  Seconds wire_free_at_ = 0.0;
  std::deque<std::uint8_t> received_;
  std::optional<PendingRead> pending_read_;
};

SimulatedLink::SimulatedLink(boost::asio::io_context& io, Clock& clock, unsigned baud)
    : state_(std::make_shared<State>(io, clock, 10.0 / static_cast<double>(baud))) {
  state_->ends[0] = new SimulatedEnd(state_, 0);
  state_->ends[1] = new SimulatedEnd(state_, 1);
}

SimulatedLink::~SimulatedLink() {
  for (int side : {0, 1}) {
    if (state_->ends[side]) state_->ends[side]->close();
  }
  delete state_->ends[0];
  delete state_->ends[1];
}

ByteStream& SimulatedLink::a() {
  return *state_->ends[0];
}
ByteStream& SimulatedLink::b() {
  return *state_->ends[1];
}

SimulatedLinkStatistics SimulatedLink::statistics() const {
  return {state_->bytes_sent[0], state_->bytes_sent[1]};
}

Seconds SimulatedLink::byte_time() const {
  return state_->byte_time;
}

}  // namespace trunnion::hal
