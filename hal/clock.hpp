// Time for the links: a steady clock for real boards and a manual clock that tests and the
// in-process simulation advance by hand, so bandwidth and timeouts are exact and instant.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>

namespace trunnion::hal {

// Seconds since the clock's epoch. Doubles: the simulation runs for hours at µs resolution.
using Seconds = double;
using TimerId = std::uint64_t;

class Clock {
 public:
  virtual ~Clock() = default;
  virtual Seconds now() const = 0;
  // Calls `callback` once, from the event loop, when now() reaches `when` (at once when it
  // already has). Returns an id for cancel().
  virtual TimerId call_at(Seconds when, std::function<void()> callback) = 0;
  // Cancels a pending call; an id that already ran or was cancelled is ignored.
  virtual void cancel(TimerId id) = 0;
};

// Wall time through asio timers on `io`.
class SteadyClock final : public Clock {
 public:
  explicit SteadyClock(boost::asio::io_context& io);
  Seconds now() const override;
  TimerId call_at(Seconds when, std::function<void()> callback) override;
  void cancel(TimerId id) override;

 private:
  boost::asio::io_context& io_;
  std::chrono::steady_clock::time_point epoch_;
  TimerId next_id_ = 1;
  std::map<TimerId, std::unique_ptr<boost::asio::steady_timer>> timers_;
};

// Simulated time: stands still until advanced. Callbacks run inside advance_*(), in time
// order (ties in the order they were scheduled).
class ManualClock final : public Clock {
 public:
  Seconds now() const override { return now_; }
  TimerId call_at(Seconds when, std::function<void()> callback) override;
  void cancel(TimerId id) override;

  // Jumps to the earliest pending call and runs every call due then. False when none is pending.
  bool advance_to_next();
  // Runs every call due up to `when`, then stands at `when`.
  void advance_to(Seconds when);
  bool has_pending() const { return !pending_.empty(); }

 private:
  struct Key {
    Seconds when;
    TimerId id;
    bool operator<(const Key& other) const {
      return when < other.when || (when == other.when && id < other.id);
    }
  };
  void run_due();

  Seconds now_ = 0.0;
  TimerId next_id_ = 1;
  std::map<Key, std::function<void()>> pending_;
  std::map<TimerId, Seconds> when_of_;
};

// Runs a simulation to quiescence or until `done()`: every ready handler on `io`, then the
// next simulated instant, and so on. Returns false when time ran out (`limit`) or nothing
// was left to happen before `done()` held.
bool run_simulation(boost::asio::io_context& io, ManualClock& clock,
                    const std::function<bool()>& done, Seconds limit);

}  // namespace trunnion::hal
