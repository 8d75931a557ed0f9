#include "drivers/grbl_session.hpp"

namespace trunnion::drivers {

GrblSession::GrblSession(hal::ByteStream& stream, hal::Clock& clock, GrblStreamer& streamer)
    : LinkSession(stream, clock), streamer_(streamer) {}

void GrblSession::pause() {
  streamer_.feed_hold();
  pump();
}

void GrblSession::unpause() {
  streamer_.resume();
  pump();
}

void GrblSession::reset() {
  streamer_.reset();
  pump();
}

void GrblSession::emergency_stop(std::string_view reason) {
  streamer_.emergency_stop(reason);
  // What the kernel still holds for the wire would reach the board first; the reset makes
  // it moot anyway, so it is dropped and the Ctrl-X goes next.
  stream().discard_output();
  pump();
}

}  // namespace trunnion::drivers
