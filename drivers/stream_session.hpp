// Drives a LineStreamer over a ByteStream on a Clock: reads reply bytes into lines, writes
// what the streamer asks for (one write at a time), and wakes it at its deadlines. Thin on
// purpose: every decision is the streamer's.
#pragma once

#include <array>
#include <boost/system/error_code.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "drivers/line_streamer.hpp"
#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"

namespace trunnion::drivers {

class StreamSession {
 public:
  StreamSession(hal::ByteStream& stream, hal::Clock& clock, LineStreamer& streamer);
  ~StreamSession();
  StreamSession(const StreamSession&) = delete;
  StreamSession& operator=(const StreamSession&) = delete;

  // `finished` runs once, when the streamer is no longer streaming and its last bytes
  // are written. `progress` (optional) runs whenever more lines are confirmed.
  void start(std::function<void()> finished, std::function<void()> progress = {});
  // When the link is lost, hold and call `reopen` every `retry_s` until it returns a stream
  // (the owner keeps it alive), then continue on it; give up after `give_up_s`. Without
  // this, a lost link fails the stream.
  void reconnect_with(std::function<hal::ByteStream*()> reopen, hal::Seconds retry_s = 0.5,
                      hal::Seconds give_up_s = 30.0);
  // M112 on the wire as soon as the current write (at most one line batch) is out, after
  // discarding what the link still queues for the wire.
  void emergency_stop(std::string_view reason = {});
  // The streamer's pause()/unpause(), and the next lines written when unpaused.
  void pause();
  void unpause();
  bool finished() const { return finished_; }
  // Sees every reply line ('<') and every write ('>') with the time, for --trace and tests.
  void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) {
    trace_ = std::move(sink);
  }

 private:
  void read();
  void pump();
  void schedule();
  void check_finished();
  void link_failed(const boost::system::error_code& ec);
  void retry_reconnect();

  hal::ByteStream* stream_;
  hal::Clock& clock_;
  LineStreamer& streamer_;
  std::array<std::uint8_t, 1024> buffer_{};
  std::string partial_line_;
  std::string writing_;
  bool write_busy_ = false;
  bool finished_ = false;
  std::size_t last_confirmed_ = 0;
  std::optional<hal::TimerId> timer_;
  std::optional<hal::Seconds> timer_at_;
  std::function<void()> on_finished_;
  std::function<void()> on_progress_;
  std::function<void(char, hal::Seconds, std::string_view)> trace_;
  std::function<hal::ByteStream*()> reopen_;
  hal::Seconds retry_s_ = 0.5;
  hal::Seconds give_up_s_ = 30.0;
  std::optional<hal::Seconds> held_since_;
  std::optional<hal::TimerId> retry_timer_;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

}  // namespace trunnion::drivers
