// Drives a GrblStreamer over a ByteStream on a Clock: the shared loop is LinkSession's
// (link_session.hpp), as for the Marlin streamer. Feed hold and resume are grbl's realtime
// `!` and `~`; the emergency stop is Ctrl-X out of band (grbl has no M112). With
// reconnect_with() a lost link holds and the streamer works out, once the board is back,
// which of the unanswered lines it ran (docs/links.md). Thin: every protocol decision is the
// streamer's.
#pragma once

#include <string_view>

#include "drivers/grbl_streamer.hpp"
#include "drivers/link_session.hpp"

namespace trunnion::drivers {

class GrblSession final : public LinkSession {
 public:
  GrblSession(hal::ByteStream& stream, hal::Clock& clock, GrblStreamer& streamer);

  // Feed hold (`!`): the board stops its axes; lines keep filling its buffer while it has
  // room, status polls go on. unpause() sends `~`.
  void pause();
  void unpause();
  // Ctrl-X: grbl drops its buffer and planner; the stream stops (the banner confirms it).
  void reset();
  // Ctrl-X as the next write, after discarding what the link still queues for the wire;
  // nothing follows it and the stream fails with the reason.
  void emergency_stop(std::string_view reason = {});

 private:
  void on_reply(std::string_view line, hal::Seconds now) override { streamer_.on_reply(line, now); }
  std::string next_bytes(hal::Seconds now) override { return streamer_.next_bytes(now); }
  std::optional<hal::Seconds> deadline() const override { return streamer_.deadline(); }
  void on_time(hal::Seconds now) override { streamer_.on_time(now); }
  bool streaming() const override { return streamer_.state() == GrblState::streaming; }
  std::size_t confirmed() const override { return streamer_.acknowledged_lines(); }
  void link_lost(std::string_view reason) override { streamer_.link_lost(reason); }
  void hold_for_reconnect() override { streamer_.hold_for_reconnect(); }
  void resume(hal::Seconds now) override { streamer_.reconnected(now); }
  bool holding() const override { return streamer_.holding(); }

  GrblStreamer& streamer_;
};

}  // namespace trunnion::drivers
