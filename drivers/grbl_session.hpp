// Drives a GrblStreamer over a ByteStream on a Clock, as StreamSession drives the Marlin
// LineStreamer: reads reply lines, writes what the streamer asks for (one write at a
// time), and wakes it at its deadlines (status polls, the reply timeout). Feed hold and
// resume are grbl's realtime `!` and `~`; the emergency stop is Ctrl-X out of band (grbl
// has no M112). Thin: every protocol decision is the streamer's.
#pragma once

#include <array>
#include <boost/system/error_code.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "drivers/grbl_streamer.hpp"
#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"

namespace trunnion::drivers {

class GrblSession {
 public:
  GrblSession(hal::ByteStream& stream, hal::Clock& clock, GrblStreamer& streamer);
  ~GrblSession();
  GrblSession(const GrblSession&) = delete;
  GrblSession& operator=(const GrblSession&) = delete;

  // `finished` runs once, when the streamer is no longer streaming and its last bytes are
  // written. `progress` (optional) runs whenever more lines are acknowledged.
  void start(std::function<void()> finished, std::function<void()> progress = {});
  // Feed hold (`!`): the board stops its axes; lines keep filling its buffer while it has
  // room, status polls go on. unpause() sends `~`.
  void pause();
  void unpause();
  // Ctrl-X: grbl drops its buffer and planner; the stream stops (the banner confirms it).
  void reset();
  // Ctrl-X as the next write, after discarding what the link still queues for the wire;
  // nothing follows it and the stream fails with the reason.
  void emergency_stop(std::string_view reason = {});
  bool finished() const { return finished_; }
  // Sees every reply line ('<') and every write ('>') with the time.
  void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) {
    trace_ = std::move(sink);
  }

 private:
  void read();
  void pump();
  void schedule();
  void check_finished();

  hal::ByteStream& stream_;
  hal::Clock& clock_;
  GrblStreamer& streamer_;
  std::array<std::uint8_t, 1024> buffer_{};
  std::string partial_line_;
  std::string writing_;
  bool write_busy_ = false;
  bool finished_ = false;
  std::size_t last_acknowledged_ = 0;
  std::optional<hal::TimerId> timer_;
  std::optional<hal::Seconds> timer_at_;
  std::function<void()> on_finished_;
  std::function<void()> on_progress_;
  std::function<void(char, hal::Seconds, std::string_view)> trace_;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

}  // namespace trunnion::drivers
