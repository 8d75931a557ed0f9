// What StreamSession (Marlin, RepRapFirmware) and GrblSession share: a protocol object driven
// over a ByteStream on a Clock. Reads reply bytes into lines, writes what the protocol asks
// for (one write at a time), wakes it at its deadlines, and, with reconnect_with(), holds
// while the link is lost and continues on the reopened one. Thin: every protocol decision is
// the derived session's streamer's, reached through the hooks below.
#pragma once

#include <array>
#include <boost/system/error_code.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"

namespace trunnion::drivers {

class LinkSession {
 public:
  LinkSession(const LinkSession&) = delete;
  LinkSession& operator=(const LinkSession&) = delete;

  // `finished` runs once, when the protocol is no longer streaming and its last bytes are
  // written. `progress` (optional) runs whenever more lines are confirmed.
  void start(std::function<void()> finished, std::function<void()> progress = {});
  // When the link is lost, hold and call `reopen` every `retry_s` until it returns a stream
  // (the owner keeps it alive), then continue on it; give up after `give_up_s`. Without
  // this, a lost link fails the stream.
  void reconnect_with(std::function<hal::ByteStream*()> reopen, hal::Seconds retry_s = 0.5,
                      hal::Seconds give_up_s = 30.0);
  bool finished() const { return finished_; }
  // Sees every reply line ('<') and every write ('>') with the time, for --trace and tests.
  void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) {
    trace_ = std::move(sink);
  }

 protected:
  LinkSession(hal::ByteStream& stream, hal::Clock& clock);
  virtual ~LinkSession();

  // The protocol, as the derived session's streamer provides it.
  virtual void on_reply(std::string_view line, hal::Seconds now) = 0;
  virtual std::string next_bytes(hal::Seconds now) = 0;
  virtual std::optional<hal::Seconds> deadline() const = 0;
  virtual void on_time(hal::Seconds now) = 0;
  virtual bool streaming() const = 0;
  virtual std::size_t confirmed() const = 0;
  virtual void link_lost(std::string_view reason) = 0;
  virtual void hold_for_reconnect() = 0;
  virtual void resume(hal::Seconds now) = 0;
  virtual bool holding() const = 0;

  // Writes what the protocol has now, re-arms the deadline timer, reports the end.
  void pump();
  hal::ByteStream& stream() { return *stream_; }
  hal::Clock& clock() { return clock_; }

 private:
  void read();
  void schedule();
  void check_finished();
  void link_failed(const boost::system::error_code& ec);
  void retry_reconnect();

  hal::ByteStream* stream_;
  hal::Clock& clock_;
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
