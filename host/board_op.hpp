// One operation of the daemon on the board (a job batch, a script, a jog, a status read),
// streamed with the dialect's protocol: LineStreamer and StreamSession for Marlin and
// RepRapFirmware, GrblStreamer and GrblSession for grblHAL (character counting, status
// reports, the error lock). The daemon sees only what both tell: how far the board took the
// lines, which it refused, how it ended.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"

namespace trunnion::host {

class BoardOp {
 public:
  static std::unique_ptr<BoardOp> line_protocol(std::vector<std::string> commands,
                                                drivers::StreamerConfig config,
                                                hal::ByteStream& link, hal::Clock& clock);
  static std::unique_ptr<BoardOp> grbl(std::vector<std::string> commands,
                                       drivers::GrblStreamerConfig config, hal::ByteStream& link,
                                       hal::Clock& clock);
  virtual ~BoardOp() = default;

  // `finished` runs once, from the session's callback, when the stream has ended.
  virtual void start(std::function<void()> finished) = 0;
  virtual bool finished() const = 0;
  virtual void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) = 0;
  // Cut short (an e-stop, a lost link): the stream fails; nothing more is written.
  virtual void abandon() = 0;

  // done, failed (failure() says why) or stopped; streaming until finished.
  virtual drivers::StreamState state() const = 0;
  virtual const std::string& failure() const = 0;
  // The first n lines the board took (each answered, with or without an error).
  virtual std::size_t confirmed_lines() const = 0;
  // The board's own words for what it refused, and how many errors it gave in all.
  virtual const std::vector<std::string>& board_errors() const = 0;
  virtual std::uint64_t board_error_count() const = 0;
  // Indices of lines the protocol knows the board refused (grbl's `error:N` answers; for
  // Marlin the daemon tells them from the replies it monitors).
  virtual std::vector<std::size_t> refused_lines() const = 0;
  // grbl: the status report that ended a stream with status_at_end (where the axes stopped).
  virtual std::optional<drivers::GrblStatus> final_status() const = 0;
};

}  // namespace trunnion::host
