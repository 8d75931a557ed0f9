#include "drivers/stream_session.hpp"

namespace trunnion::drivers {

StreamSession::StreamSession(hal::ByteStream& stream, hal::Clock& clock, LineStreamer& streamer)
    : LinkSession(stream, clock), streamer_(streamer) {}

void StreamSession::emergency_stop(std::string_view reason) {
  streamer_.emergency_stop(reason);
  // What the kernel still holds for the wire would go first: at 115200 baud a full window
  // (255 bytes) is 22 ms. Dropped instead; the M112's leading newline ends the cut line.
  stream().discard_output();
  pump();
}

void StreamSession::pause() {
  streamer_.pause();
}

void StreamSession::unpause() {
  streamer_.unpause();
  pump();
}

}  // namespace trunnion::drivers
