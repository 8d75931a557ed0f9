// Connects a simulated board (LineBoard, GrblBoard) to a ByteStream and a Clock: received bytes
// go in, replies go out, and the board is advanced whenever it has something due. The same runner
// serves the in-process simulated link (ManualClock) and trunnion-simboard's pty (SteadyClock).
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <string>

#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"
#include "sim/simulated_board.hpp"

namespace trunnion::sim {

class BoardRunner {
 public:
  BoardRunner(SimulatedBoard& board, hal::ByteStream& stream, hal::Clock& clock);
  ~BoardRunner();
  BoardRunner(const BoardRunner&) = delete;
  BoardRunner& operator=(const BoardRunner&) = delete;

  // Starts reading and sends what the board has to say (its boot banner).
  void start();
  // Called when a disconnect fault closed the link; the owner may reconnect the board
  // with attach().
  void on_fault_disconnect(std::function<void()> handler) { disconnected_ = std::move(handler); }
  // Continues on a new stream after a disconnect (the board keeps its state).
  void attach(hal::ByteStream& stream);

 private:
  void read();
  void flush();
  void schedule();
  void step();

  SimulatedBoard& board_;
  hal::ByteStream* stream_;
  hal::Clock& clock_;
  std::array<std::uint8_t, 512> buffer_{};
  std::string writing_;
  std::string waiting_;
  bool write_busy_ = false;
  std::optional<hal::TimerId> timer_;
  std::optional<Seconds> timer_at_;
  std::function<void()> disconnected_;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

}  // namespace trunnion::sim
