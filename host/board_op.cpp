#include "host/board_op.hpp"

#include "drivers/grbl_session.hpp"
#include "drivers/stream_session.hpp"

namespace trunnion::host {
namespace {

class LineProtocolOp final : public BoardOp {
 public:
  LineProtocolOp(std::vector<std::string> commands, drivers::StreamerConfig config,
                 hal::ByteStream& link, hal::Clock& clock)
      : streamer_(std::move(commands), config), session_(link, clock, streamer_) {}

  void start(std::function<void()> finished) override { session_.start(std::move(finished)); }
  bool finished() const override { return session_.finished(); }
  void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) override {
    session_.trace(std::move(sink));
  }
  void abandon() override { streamer_.emergency_stop(); }
  drivers::StreamState state() const override { return streamer_.state(); }
  const std::string& failure() const override { return streamer_.failure(); }
  std::size_t confirmed_lines() const override { return streamer_.confirmed_lines(); }
  const std::vector<std::string>& board_errors() const override { return streamer_.board_errors(); }
  std::uint64_t board_error_count() const override { return streamer_.statistics().board_errors; }
  std::vector<std::size_t> refused_lines() const override { return {}; }
  std::optional<drivers::GrblStatus> final_status() const override { return std::nullopt; }

 private:
  drivers::LineStreamer streamer_;
  drivers::StreamSession session_;
};

class GrblOp final : public BoardOp {
 public:
  GrblOp(std::vector<std::string> commands, drivers::GrblStreamerConfig config,
         hal::ByteStream& link, hal::Clock& clock)
      : status_at_end_(config.status_at_end),
        streamer_(std::move(commands), std::move(config)),
        session_(link, clock, streamer_) {}

  void start(std::function<void()> finished) override { session_.start(std::move(finished)); }
  bool finished() const override { return session_.finished(); }
  void trace(std::function<void(char, hal::Seconds, std::string_view)> sink) override {
    session_.trace(std::move(sink));
  }
  void abandon() override { streamer_.link_lost("cut short"); }
  drivers::StreamState state() const override {
    switch (streamer_.state()) {
      case drivers::GrblState::done:
        return drivers::StreamState::done;
      case drivers::GrblState::failed:
        return drivers::StreamState::failed;
      case drivers::GrblState::streaming:
        break;
    }
    return drivers::StreamState::streaming;
  }
  const std::string& failure() const override { return streamer_.failure(); }
  std::size_t confirmed_lines() const override { return streamer_.acknowledged_lines(); }
  const std::vector<std::string>& board_errors() const override { return streamer_.line_errors(); }
  std::uint64_t board_error_count() const override { return streamer_.line_errors().size(); }
  std::vector<std::size_t> refused_lines() const override { return streamer_.refused_lines(); }
  std::optional<drivers::GrblStatus> final_status() const override {
    if (!status_at_end_ || streamer_.state() != drivers::GrblState::done) return std::nullopt;
    return streamer_.last_status();
  }

 private:
  bool status_at_end_;
  drivers::GrblStreamer streamer_;
  drivers::GrblSession session_;
};

}  // namespace

std::unique_ptr<BoardOp> BoardOp::line_protocol(std::vector<std::string> commands,
                                                drivers::StreamerConfig config,
                                                hal::ByteStream& link, hal::Clock& clock) {
  return std::make_unique<LineProtocolOp>(std::move(commands), config, link, clock);
}

std::unique_ptr<BoardOp> BoardOp::grbl(std::vector<std::string> commands,
                                       drivers::GrblStreamerConfig config, hal::ByteStream& link,
                                       hal::Clock& clock) {
  return std::make_unique<GrblOp>(std::move(commands), std::move(config), link, clock);
}

}  // namespace trunnion::host
