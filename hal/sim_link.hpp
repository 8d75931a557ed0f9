// An in-process serial link: two ByteStream ends whose bytes cross at the configured baud
// (10 bits a byte: start, 8 data, stop), on any Clock. On a ManualClock the bandwidth limit
// is exact and costs no wall time, so a host that streams too slowly starves the board in
// tests just as it would on the wire.
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <utility>

#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"

namespace trunnion::hal {

struct SimulatedLinkStatistics {
  std::uint64_t bytes_a_to_b = 0;
  std::uint64_t bytes_b_to_a = 0;
};

class SimulatedLink {
 public:
  // Both ends post their handlers on `io`; `clock` must outlive them.
  SimulatedLink(boost::asio::io_context& io, Clock& clock, unsigned baud);
  ~SimulatedLink();
  SimulatedLink(const SimulatedLink&) = delete;
  SimulatedLink& operator=(const SimulatedLink&) = delete;

  ByteStream& a();
  ByteStream& b();
  SimulatedLinkStatistics statistics() const;
  // Seconds one byte occupies the wire.
  Seconds byte_time() const;

  struct State;

 private:
  std::shared_ptr<State> state_;
};

}  // namespace trunnion::hal
