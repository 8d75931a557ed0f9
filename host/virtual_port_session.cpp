#include "host/virtual_port_session.hpp"

#include <fmt/format.h>

#include <span>
#include <system_error>

namespace trunnion::host {

VirtualPortSession::VirtualPortSession(boost::asio::io_context& io, std::ostream& log,
                                       Daemon daemon)
    : io_(io), log_(log), daemon_(std::move(daemon)) {}

bool VirtualPortSession::open(const std::filesystem::path& link, std::string& error) {
  try {
    pty_ = hal::PtyMaster::open(io_, /*hold_slave_open=*/true);
  } catch (const std::system_error& e) {
    error = std::string("cannot create the virtual port's pty: ") + e.what();
    return false;
  }
  std::error_code ec;
  link_ = link;
  if (std::filesystem::is_symlink(link, ec)) std::filesystem::remove(link, ec);
  std::filesystem::create_symlink(pty_->slave_path(), link, ec);
  if (ec) {
    error = link.string() + ": " + ec.message();
    return false;
  }
  log_ << "serve: virtual port " << link.string() << " -> " << pty_->slave_path() << std::endl;
  write("start");
  read();
  return true;
}

void VirtualPortSession::close() {
  if (!pty_) return;
  pty_->hang_up();
  std::error_code ec;
  std::filesystem::remove(link_, ec);
}

void VirtualPortSession::read() {
  pty_->async_read_some(buffer_, [this](const boost::system::error_code& ec, std::size_t n) {
    if (ec) return;  // closed at close()
    for (std::size_t i = 0; i < n; ++i) {
      const char c = static_cast<char>(buffer_[i]);
      if (c == '\n' || c == '\r') {
        if (!partial_.empty()) on_line(partial_);
        partial_.clear();
      } else if (partial_.size() < 256) {
        partial_.push_back(c);
      }
    }
    read();
  });
}

void VirtualPortSession::on_line(const std::string& line) {
  VirtualReply reply = marlin_.receive(line, daemon_.model());
  if (reply.emergency_stop) daemon_.emergency_stop("M112 on the virtual port");
  for (const std::string& l : reply.lines) write(l);
  if (!reply.forward) return;
  const bool from_model = reply.answer_from_model;
  const bool m114 = *reply.forward == "M114";
  const std::string why = daemon_.submit(*reply.forward, from_model,
                                         [this, from_model, m114](const BoardAnswer& answer) {
                                           if (from_model && answer.done) {
                                             // Its answer is in the model now: in the format the
                                             // host parses.
                                             const VirtualBoardState v = daemon_.model();
                                             if (m114) {
                                               write(virtual_m114(v));
                                               write("ok");
                                             } else {
                                               write(virtual_m105(v));
                                             }
                                             return;
                                           }
                                           for (const std::string& l : answer.output) {
                                             if (l.rfind("ok", 0) != 0) write(l);
                                           }
                                           if (!answer.done) write("Error:" + answer.failure);
                                           write("ok");
                                         });
  if (!why.empty()) {
    write(fmt::format("Error:trunnion refused {}: {}", *reply.forward, why));
    write("ok");
  }
}

void VirtualPortSession::write(std::string line) {
  if (!pty_) return;
  writes_.push_back(std::move(line) + "\n");
  flush();
}

void VirtualPortSession::flush() {
  if (writing_ || writes_.empty() || !pty_) return;
  writing_ = true;
  const std::string& front = writes_.front();
  pty_->async_write(std::span(reinterpret_cast<const std::uint8_t*>(front.data()), front.size()),
                    [this](const boost::system::error_code& ec, std::size_t) {
                      writing_ = false;
                      writes_.pop_front();
                      if (ec) {
                        writes_.clear();
                        return;
                      }
                      flush();
                    });
}

}  // namespace trunnion::host
