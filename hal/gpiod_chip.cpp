#include "hal/gpiod_chip.hpp"

#include <fmt/format.h>
#include <gpiod.h>

#include <array>
#include <boost/asio/posix/stream_descriptor.hpp>
#include <cerrno>
#include <system_error>

namespace trunnion::hal {

namespace {

[[noreturn]] void throw_errno(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

gpiod_line* get_line(gpiod_chip* chip, const std::string& chip_name, unsigned offset) {
  gpiod_line* line = gpiod_chip_get_line(chip, offset);
  if (!line) throw_errno(fmt::format("{} line {}", chip_name, offset));
  return line;
}

int request_flags(const GpioRequest& request) {
  return request.active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
}

class GpiodInput final : public GpioInput {
 public:
  // Takes the requested line; releases it (and so closes its descriptor) on failure too.
  GpiodInput(boost::asio::io_context& io, gpiod_line* line, std::string name)
      : line_(line), name_(std::move(name)), descriptor_(io) {
    const int fd = gpiod_line_event_get_fd(line);
    boost::system::error_code ec;
    if (fd >= 0) descriptor_.assign(fd, ec);
    if (!ec && fd >= 0) descriptor_.non_blocking(true, ec);
    if (fd < 0 || ec) {
      const int error = fd < 0 ? errno : ec.value();
      if (descriptor_.is_open()) descriptor_.release();
      gpiod_line_release(line_);
      throw std::system_error(error, std::generic_category(), name_ + ": its event descriptor");
    }
    wait();
  }
  ~GpiodInput() override {
    *alive_ = false;
    boost::system::error_code ignored;
    descriptor_.cancel(ignored);
    descriptor_.release();  // libgpiod owns the descriptor and closes it on release
    gpiod_line_release(line_);
  }
  boost::asio::any_io_executor executor() override { return descriptor_.get_executor(); }
  bool value() override {
    const int v = gpiod_line_get_value(line_);
    if (v < 0) throw_errno(name_ + ": reading the value");
    return v == 1;
  }
  void on_edge(GpioEdgeHandler handler) override { handler_ = std::move(handler); }
  std::string name() const override { return name_; }

 private:
  void wait() {
    descriptor_.async_wait(boost::asio::posix::stream_descriptor::wait_read,
                           [this, alive = alive_](const boost::system::error_code& ec) {
                             if (!*alive || ec) return;
                             drain();
                             if (*alive) wait();
                           });
  }
  void drain() {
    std::array<gpiod_line_event, 16> events{};
    for (;;) {
      const int n = gpiod_line_event_read_multiple(line_, events.data(),
                                                   static_cast<unsigned>(events.size()));
      if (n <= 0) return;                          // EAGAIN: drained
      const std::shared_ptr<bool> alive = alive_;  // outlives a handler that releases the line
      for (int i = 0; i < n; ++i) {
        const gpiod_line_event& e = events[static_cast<std::size_t>(i)];
        // Both-edge requests stamp each event with the value after it, after active-low.
        GpioEdge edge{e.event_type == GPIOD_LINE_EVENT_RISING_EDGE,
                      static_cast<std::int64_t>(e.ts.tv_sec) * 1'000'000'000 + e.ts.tv_nsec};
        if (handler_) handler_(edge);
        if (!*alive) return;  // the handler released the line
      }
    }
  }

  gpiod_line* line_;
  std::string name_;
  boost::asio::posix::stream_descriptor descriptor_;
  GpioEdgeHandler handler_;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

class GpiodOutput final : public GpioOutput {
 public:
  GpiodOutput(gpiod_line* line, std::string name, bool initial)
      : line_(line), name_(std::move(name)), value_(initial) {}
  ~GpiodOutput() override { gpiod_line_release(line_); }
  void set(bool active) override {
    if (gpiod_line_set_value(line_, active ? 1 : 0) < 0) throw_errno(name_ + ": setting the value");
    value_ = active;
  }
  bool value() const override { return value_; }
  std::string name() const override { return name_; }

 private:
  gpiod_line* line_;
  std::string name_;
  bool value_;
};

}  // namespace

GpiodChip::GpiodChip(boost::asio::io_context& io, const std::string& name)
    : io_(io), name_(name), chip_(gpiod_chip_open_lookup(name.c_str())) {
  if (!chip_) throw_errno(fmt::format("opening GPIO chip '{}'", name));
}

GpiodChip::~GpiodChip() {
  gpiod_chip_close(chip_);
}

std::unique_ptr<GpioInput> GpiodChip::request_input(const GpioRequest& request) {
  gpiod_line* line = get_line(chip_, name_, request.offset);
  const std::string line_name = fmt::format("{} line {}", name_, request.offset);
  if (gpiod_line_request_both_edges_events_flags(line, request.consumer.c_str(),
                                                 request_flags(request)) < 0) {
    throw_errno(line_name + ": requesting both edges");
  }
  return std::make_unique<GpiodInput>(io_, line, line_name);
}

std::unique_ptr<GpioOutput> GpiodChip::request_output(const GpioRequest& request, bool initial) {
  gpiod_line* line = get_line(chip_, name_, request.offset);
  const std::string line_name = fmt::format("{} line {}", name_, request.offset);
  if (gpiod_line_request_output_flags(line, request.consumer.c_str(), request_flags(request),
                                      initial ? 1 : 0) < 0) {
    throw_errno(line_name + ": requesting an output");
  }
  return std::make_unique<GpiodOutput>(line, line_name, initial);
}

}  // namespace trunnion::hal
