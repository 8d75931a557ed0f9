// Drives a LineStreamer (Marlin, RepRapFirmware) over a ByteStream on a Clock: the shared
// loop is LinkSession's (link_session.hpp); this adds M112 and the pause. Thin on purpose:
// every decision is the streamer's.
#pragma once

#include <string_view>

#include "drivers/line_streamer.hpp"
#include "drivers/link_session.hpp"

namespace trunnion::drivers {

class StreamSession final : public LinkSession {
 public:
  StreamSession(hal::ByteStream& stream, hal::Clock& clock, LineStreamer& streamer);

  // M112 on the wire as soon as the current write (at most one line batch) is out, after
  // discarding what the link still queues for the wire.
  void emergency_stop(std::string_view reason = {});
  // The streamer's pause()/unpause(), and the next lines written when unpaused.
  void pause();
  void unpause();

 private:
  void on_reply(std::string_view line, hal::Seconds now) override { streamer_.on_reply(line, now); }
  std::string next_bytes(hal::Seconds now) override { return streamer_.next_bytes(now); }
  std::optional<hal::Seconds> deadline() const override { return streamer_.deadline(); }
  void on_time(hal::Seconds now) override { streamer_.on_time(now); }
  bool streaming() const override { return streamer_.state() == StreamState::streaming; }
  std::size_t confirmed() const override { return streamer_.confirmed_lines(); }
  void link_lost(std::string_view reason) override { streamer_.link_lost(reason); }
  void hold_for_reconnect() override { streamer_.hold_for_reconnect(); }
  void resume(hal::Seconds now) override { streamer_.resume(now); }
  bool holding() const override { return streamer_.holding(); }

  LineStreamer& streamer_;
};

}  // namespace trunnion::drivers
