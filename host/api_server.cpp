#include "host/api_server.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>

#include <algorithm>
#include <boost/asio/read_until.hpp>
#include <boost/asio/write.hpp>
#include <chrono>

#include "host/text_escape.hpp"

namespace trunnion::host {

namespace asio = boost::asio;
using nlohmann::json;
using local = asio::local::stream_protocol;
using generic = asio::generic::stream_protocol;
using tcp = asio::ip::tcp;

namespace {

asio::steady_timer::duration seconds(double s) {
  return std::chrono::duration_cast<asio::steady_timer::duration>(std::chrono::duration<double>(s));
}

// A process the daemon's process starts (a test's child, a helper) must not inherit a
// listener: while it held one, connects to the socket's path would queue where nobody accepts.
void close_on_exec(int fd) {
  ::fcntl(fd, F_SETFD, ::fcntl(fd, F_GETFD) | FD_CLOEXEC);
}

// After a failed accept: wait this long first, doubling up to the last.
constexpr double kFirstBackoffS = 0.01;
constexpr double kLongestBackoffS = 1.0;

}  // namespace

bool ApiServer::Quiet::now(std::size_t& left_out) {
  const auto t = std::chrono::steady_clock::now();
  if (written_ && t - last_ < std::chrono::seconds(10)) {
    ++left_out_;
    return false;
  }
  written_ = true;
  last_ = t;
  left_out = left_out_;
  left_out_ = 0;
  return true;
}

struct ApiServer::Listener {
  Listener(asio::io_context& io, const char* name_) : name(name_), retry(io) {}
  const char* name;
  std::function<void()> arm;  // one async_accept
  asio::steady_timer retry;
  double backoff_s = kFirstBackoffS;
  bool failing = false;       // since the last accept that worked
  bool said_failing = false;  // and the log said so
  Quiet failures;
};

namespace {

std::string left_out_note(std::size_t n) {
  return n == 0 ? std::string() : fmt::format(" ({} more like it since the last one logged)", n);
}

}  // namespace

ApiServer::ApiServer(asio::io_context& io, std::ostream& log, ApiServerLimits limits,
                     Handler handler)
    : io_(io),
      log_(log),
      limits_(limits),
      handler_(std::move(handler)),
      unix_acceptor_(io),
      tcp_acceptor_(io) {}

ApiServer::~ApiServer() {
  close();
}

bool ApiServer::listen_unix(const std::filesystem::path& path, std::string& error) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  if (ec) {
    error = path.parent_path().string() + ": " + ec.message();
    return false;
  }
  // A socket left by a daemon that died: remove it if nobody answers on it.
  if (fs::exists(fs::symlink_status(path))) {
    local::socket probe(io_);
    boost::system::error_code connect_error;
    probe.connect(local::endpoint(path.string()), connect_error);
    if (!connect_error) {
      error = path.string() + ": another daemon is listening there";
      return false;
    }
    fs::remove(path, ec);
  }
  boost::system::error_code bind_error;
  unix_acceptor_.open(local(), bind_error);
  if (!bind_error) unix_acceptor_.bind(local::endpoint(path.string()), bind_error);
  if (!bind_error) unix_acceptor_.listen(asio::socket_base::max_listen_connections, bind_error);
  if (bind_error) {
    error = path.string() + ": " + bind_error.message();
    return false;
  }
  close_on_exec(unix_acceptor_.native_handle());
  socket_path_ = path;
  ::chmod(path.c_str(), 0660);
  unix_listener_ = std::make_unique<Listener>(io_, "unix socket");
  unix_listener_->arm = [this] {
    unix_acceptor_.async_accept([this](const boost::system::error_code& ec, local::socket s) {
      if (!unix_acceptor_.is_open() || ec == asio::error::operation_aborted) return;
      if (ec) return accept_failed(*unix_listener_, ec);
      // The socket's mode (0660) is the unix side's authentication.
      add(generic::socket(std::move(s)), false);
      accept(*unix_listener_);
    });
  };
  accept(*unix_listener_);
  return true;
}

bool ApiServer::listen_tcp(const TcpListen& where, std::string token, std::string& error) {
  boost::system::error_code ec;
  const asio::ip::address address = asio::ip::make_address(where.address, ec);
  if (ec) {
    error =
        "'" + where.address + "' is not an IP address; expected e.g. 127.0.0.1, 0.0.0.0 or [::1]";
    return false;
  }
  const tcp::endpoint endpoint(address, where.port);
  tcp_acceptor_.open(endpoint.protocol(), ec);
  if (!ec) tcp_acceptor_.set_option(tcp::acceptor::reuse_address(true), ec);
  if (!ec) tcp_acceptor_.bind(endpoint, ec);
  if (!ec) tcp_acceptor_.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) {
    error = ec.message();
    return false;
  }
  close_on_exec(tcp_acceptor_.native_handle());
  tcp_token_ = std::move(token);
  tcp_listener_ = std::make_unique<Listener>(io_, "TCP listener");
  tcp_listener_->arm = [this] {
    tcp_acceptor_.async_accept([this](const boost::system::error_code& ec, tcp::socket s) {
      if (!tcp_acceptor_.is_open() || ec == asio::error::operation_aborted) return;
      if (ec) return accept_failed(*tcp_listener_, ec);
      boost::system::error_code ignored;
      s.set_option(tcp::no_delay(true), ignored);
      add(generic::socket(std::move(s)), true);
      accept(*tcp_listener_);
    });
  };
  accept(*tcp_listener_);
  return true;
}

void ApiServer::close() {
  boost::system::error_code ignored;
  unix_acceptor_.close(ignored);
  tcp_acceptor_.close(ignored);
  if (unix_listener_) unix_listener_->retry.cancel();
  if (tcp_listener_) tcp_listener_->retry.cancel();
  for (const auto& c : connections_) c->socket.close(ignored);
  connections_.clear();
}

std::optional<tcp::endpoint> ApiServer::tcp_endpoint() const {
  boost::system::error_code ec;
  if (!tcp_acceptor_.is_open()) return std::nullopt;
  const tcp::endpoint bound = tcp_acceptor_.local_endpoint(ec);
  if (ec) return std::nullopt;
  return bound;
}

void ApiServer::accept(Listener& listener) {
  if (listener.failing && listener.said_failing) {
    log_ << "serve: the " << listener.name << " accepts clients again" << std::endl;
  }
  listener.failing = false;
  listener.said_failing = false;
  listener.backoff_s = kFirstBackoffS;
  listener.arm();
}

// EMFILE, ENFILE, ENOBUFS...: the waiting client stays in the backlog. A connection that has
// not greeted yet gives up its descriptor, and the accept is tried again after a pause that
// doubles while it keeps failing (it never stops being tried).
void ApiServer::accept_failed(Listener& listener, const boost::system::error_code& ec) {
  const bool freed = close_oldest_waiting();
  std::size_t left_out = 0;
  if (!listener.failing && listener.failures.now(left_out)) {
    log_ << fmt::format("serve: the {} cannot accept a client: {}; {}retrying{}", listener.name,
                        ec.message(), freed ? "closed the oldest silent client, " : "",
                        left_out_note(left_out))
         << std::endl;
    listener.said_failing = true;
  }
  listener.failing = true;
  listener.retry.expires_after(seconds(freed ? 0.0 : listener.backoff_s));
  listener.backoff_s = std::min(kLongestBackoffS, listener.backoff_s * 2);
  listener.retry.async_wait([&listener](const boost::system::error_code& wait_error) {
    if (wait_error) return;
    listener.arm();
  });
}

void ApiServer::add(generic::socket socket, bool tcp) {
  std::size_t waiting = 0;
  for (const auto& c : connections_) waiting += c->greeted ? 0 : 1;
  if (waiting >= limits_.max_waiting_connections) close_oldest_waiting();
  close_on_exec(socket.native_handle());
  auto c = std::make_shared<ApiConnection>(std::move(socket), tcp, next_number_++,
                                           limits_.max_request_bytes);
  connections_.push_back(c);
  expect_greeting(c);
  read(c);
}

void ApiServer::expect_greeting(const std::shared_ptr<ApiConnection>& c) {
  auto deadline = std::make_shared<asio::steady_timer>(io_, seconds(limits_.greeting_timeout_s));
  deadline->async_wait([this, deadline, weak = std::weak_ptr<ApiConnection>(c)](
                           const boost::system::error_code& ec) {
    const std::shared_ptr<ApiConnection> c = weak.lock();
    if (ec || !c || c->greeted || !c->socket.is_open()) return;
    std::size_t left_out = 0;
    if (quiet("silent").now(left_out)) {
      log_ << fmt::format("serve: {} {} within {} s; connection closed{}", who(*c),
                          c->tcp ? "sent no token" : "sent nothing", limits_.greeting_timeout_s,
                          left_out_note(left_out))
           << std::endl;
    }
    close_connection(c);
  });
}

bool ApiServer::close_oldest_waiting() {
  const auto oldest = std::find_if(connections_.begin(), connections_.end(),
                                   [](const auto& c) { return !c->greeted && !c->closing; });
  if (oldest == connections_.end()) return false;
  const std::shared_ptr<ApiConnection> c = *oldest;
  std::size_t left_out = 0;
  if (quiet("evicted").now(left_out)) {
    log_ << fmt::format("serve: {} has not spoken and others wait; connection closed{}", who(*c),
                        left_out_note(left_out))
         << std::endl;
  }
  close_connection(c);
  return true;
}

void ApiServer::read(const std::shared_ptr<ApiConnection>& c) {
  if (c->reading || c->closing || !c->socket.is_open()) return;
  if (c->pending >= limits_.max_pending_requests) return;  // read again once answers went out
  c->reading = true;
  asio::async_read_until(
      c->socket, c->input, '\n', [this, c](const boost::system::error_code& ec, std::size_t n) {
        c->reading = false;
        if (ec) {
          if (ec == asio::error::not_found) {
            c->closing = true;
            send(c, api_error(nullptr, ApiError::invalid_request,
                              fmt::format("a request line longer than {} KiB; connection closed",
                                          limits_.max_request_bytes / 1024)));
            return;
          }
          close_connection(c);
          return;
        }
        std::string line(asio::buffers_begin(c->input.data()),
                         asio::buffers_begin(c->input.data()) + static_cast<std::ptrdiff_t>(n - 1));
        c->input.consume(n);
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (!line.empty()) handle_line(c, line);
        read(c);
      });
}

void ApiServer::handle_line(const std::shared_ptr<ApiConnection>& c, const std::string& line) {
  if (c->closing) return;
  ApiParse parsed = parse_api_request(line);
  if (c->tcp && !c->greeted) {
    authenticate(c, parsed);
    return;
  }
  c->greeted = true;
  if (!parsed.request) {
    send(c, parsed.error_response);
    return;
  }
  ++c->pending;
  handler_(*c, *parsed.request, [this, weak = std::weak_ptr<ApiConnection>(c)](json response) {
    if (const auto strong = weak.lock()) answered(strong, std::move(response));
  });
}

// The first message of a TCP connection: the token, or a refusal and the connection closes.
void ApiServer::authenticate(const std::shared_ptr<ApiConnection>& c, const ApiParse& parsed) {
  if (parsed.request && parsed.request->method == "auth" &&
      tokens_equal(parsed.request->params["token"].get<std::string>(), tcp_token_)) {
    c->greeted = true;
    send(c, api_result(parsed.request->id, {{"authenticated", true}}));
    return;
  }
  const json id = parsed.request ? parsed.request->id : json(nullptr);
  const bool tried = parsed.request && parsed.request->method == "auth";
  std::size_t left_out = 0;
  if (quiet(tried ? "wrong token" : "no auth").now(left_out)) {
    log_ << "serve: " << who(*c) << (tried ? " gave a wrong token" : " did not authenticate")
         << "; connection closed" << left_out_note(left_out) << std::endl;
  }
  c->closing = true;
  send(c, api_error(id, ApiError::refused,
                    tried ? "auth: wrong token; connection closed"
                          : "authenticate first: the first message over TCP must be "
                            "{\"method\": \"auth\", \"params\": {\"token\": ...}}; "
                            "connection closed"));
}

void ApiServer::answered(const std::shared_ptr<ApiConnection>& c, json response) {
  if (c->pending > 0) --c->pending;
  send(c, response);
  read(c);
}

void ApiServer::send(const std::shared_ptr<ApiConnection>& c, const json& message) {
  if (!c->socket.is_open()) return;
  std::string text = dump_json(message) + "\n";
  // One answer larger than the bound still goes to a client that keeps up.
  if (!c->output.empty() && c->output_bytes + text.size() > limits_.max_output_bytes) {
    drop(c, fmt::format("does not read its answers ({} bytes wait, at most {})",
                        c->output_bytes + text.size(), limits_.max_output_bytes));
    return;
  }
  c->output_bytes += text.size();
  c->output.push_back(std::move(text));
  flush(c);
}

void ApiServer::flush(const std::shared_ptr<ApiConnection>& c) {
  if (c->writing || c->output.empty() || !c->socket.is_open()) return;
  c->writing = true;
  asio::async_write(c->socket, asio::buffer(c->output.front()),
                    [this, c](const boost::system::error_code& ec, std::size_t) {
                      c->writing = false;
                      if (c->output.empty()) return;  // dropped meanwhile
                      c->output_bytes -= c->output.front().size();
                      c->output.pop_front();
                      if (ec) {
                        close_connection(c);
                        return;
                      }
                      if (c->output.empty() && c->closing) {
                        close_connection(c);
                        return;
                      }
                      flush(c);
                    });
}

void ApiServer::drop(const std::shared_ptr<ApiConnection>& c, const std::string& why) {
  log_ << fmt::format("serve: {} {}; connection closed", who(*c), why) << std::endl;
  close_connection(c);
}

void ApiServer::close_connection(const std::shared_ptr<ApiConnection>& c) {
  boost::system::error_code ignored;
  c->socket.shutdown(generic::socket::shutdown_both, ignored);
  c->socket.close(ignored);
  c->output.clear();
  c->output_bytes = 0;
  c->subscribed = false;
  connections_.remove(c);
}

ApiServer::Quiet& ApiServer::quiet(const std::string& kind) {
  return quiet_[kind];
}

std::string ApiServer::who(const ApiConnection& c) const {
  return fmt::format("{} client {}", c.tcp ? "TCP" : "unix-socket", c.number);
}

}  // namespace trunnion::host
