#include "hal/clock.hpp"

#include <boost/asio/post.hpp>

namespace trunnion::hal {

SteadyClock::SteadyClock(boost::asio::io_context& io)
    : io_(io), epoch_(std::chrono::steady_clock::now()) {}

Seconds SteadyClock::now() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - epoch_).count();
}

TimerId SteadyClock::call_at(Seconds when, std::function<void()> callback) {
  const TimerId id = next_id_++;
  auto timer = std::make_unique<boost::asio::steady_timer>(io_);
  timer->expires_at(epoch_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                 std::chrono::duration<double>(when)));
  timer->async_wait([this, id, callback = std::move(callback)](boost::system::error_code ec) {
    if (ec) return;  // cancelled
    timers_.erase(id);
    callback();
  });
  timers_.emplace(id, std::move(timer));
  return id;
}

void SteadyClock::cancel(TimerId id) {
  // The timer's handler still runs once with operation_aborted, so the timer must outlive
  // it: hand its ownership to a posted no-op.
  auto found = timers_.find(id);
  if (found == timers_.end()) return;
  std::shared_ptr<boost::asio::steady_timer> timer = std::move(found->second);
  timers_.erase(found);
  timer->cancel();
  boost::asio::post(io_, [timer] {});
}

TimerId ManualClock::call_at(Seconds when, std::function<void()> callback) {
  const TimerId id = next_id_++;
  if (when < now_) when = now_;
  pending_.emplace(Key{when, id}, std::move(callback));
  when_of_.emplace(id, when);
  return id;
}

void ManualClock::cancel(TimerId id) {
  auto found = when_of_.find(id);
  if (found == when_of_.end()) return;
  pending_.erase(Key{found->second, id});
  when_of_.erase(found);
}

void ManualClock::run_due() {
  while (!pending_.empty() && pending_.begin()->first.when <= now_) {
    auto first = pending_.begin();
    std::function<void()> callback = std::move(first->second);
    when_of_.erase(first->first.id);
    pending_.erase(first);
    callback();
  }
}

bool ManualClock::advance_to_next() {
  if (pending_.empty()) return false;
  now_ = std::max(now_, pending_.begin()->first.when);
  run_due();
  return true;
}

void ManualClock::advance_to(Seconds when) {
  while (!pending_.empty() && pending_.begin()->first.when <= when) {
    now_ = std::max(now_, pending_.begin()->first.when);
    run_due();
  }
  now_ = std::max(now_, when);
}

bool run_simulation(boost::asio::io_context& io, ManualClock& clock,
                    const std::function<bool()>& done, Seconds limit) {
  for (;;) {
    io.restart();
    io.poll();
    if (done()) return true;
    if (!clock.has_pending()) return false;
    if (clock.now() > limit) return false;
    clock.advance_to_next();
  }
}

}  // namespace trunnion::hal
