// The daemon's API listeners (docs/api.md): the unix socket and the optional TCP listener,
// their connections, and the limits that keep one client from stopping service for others:
// a failed accept (EMFILE...) backs off and re-arms; a connection that says nothing by its
// deadline, or is the oldest of too many that have not, is closed; a client that does not
// read its answers is dropped once max_output_bytes wait for it; a client with
// max_pending_requests unanswered is not read from until answers go out.
#pragma once

#include <boost/asio/generic/stream_protocol.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/streambuf.hpp>
#include <chrono>
#include <deque>
#include <filesystem>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>

#include "host/api.hpp"

namespace trunnion::host {

struct ApiServerLimits {
  // A unix client's first request, a TCP client's `auth`, within this.
  double greeting_timeout_s = 10.0;
  // Connections that have not greeted yet; the oldest is closed to let a new one in.
  std::size_t max_waiting_connections = 64;
  // Answers queued for one client and not yet taken by it.
  std::size_t max_output_bytes = 1u << 20;
  // Requests of one client the daemon has not answered yet (G-code waits for the board).
  std::size_t max_pending_requests = 64;
  // The longest request line.
  std::size_t max_request_bytes = 1u << 16;
};

// One API client, on the unix socket or over TCP.
struct ApiConnection : std::enable_shared_from_this<ApiConnection> {
  ApiConnection(boost::asio::generic::stream_protocol::socket s, bool over_tcp, std::size_t id,
                std::size_t max_request_bytes)
      : socket(std::move(s)), input(max_request_bytes), tcp(over_tcp), number(id) {}

  boost::asio::generic::stream_protocol::socket socket;
  boost::asio::streambuf input;
  std::deque<std::string> output;
  std::size_t output_bytes = 0;  // of `output`, the one being written included
  bool writing = false;
  bool reading = false;     // a read is pending
  bool tcp = false;         // over TCP: the first message must be `auth`
  bool greeted = false;     // it sent its first request (over TCP: authenticated)
  bool closing = false;     // refused: closed once the refusal has been written
  std::size_t pending = 0;  // requests not answered yet
  std::size_t number = 0;   // for the log
  // The daemon's: whether it gets status.update pushes, and what it heard last.
  bool subscribed = false;
  nlohmann::json last_status;
};

class ApiServer {
 public:
  using Reply = std::function<void(nlohmann::json)>;
  // A request of a greeted connection; `reply` answers it (at most once, from the loop).
  using Handler = std::function<void(ApiConnection&, const ApiRequest&, Reply reply)>;

  ApiServer(boost::asio::io_context& io, std::ostream& log, ApiServerLimits limits,
            Handler handler);
  ~ApiServer();
  ApiServer(const ApiServer&) = delete;
  ApiServer& operator=(const ApiServer&) = delete;

  // The unix socket at `path` (mode 0660; a socket left by a dead daemon is replaced, one
  // that answers is not). False with `error`.
  bool listen_unix(const std::filesystem::path& path, std::string& error);
  // TCP at `where`; every connection authenticates with `token` first.
  bool listen_tcp(const TcpListen& where, std::string token, std::string& error);
  // Closes the listeners and every connection.
  void close();

  bool unix_open() const { return unix_acceptor_.is_open(); }
  std::optional<boost::asio::ip::tcp::endpoint> tcp_endpoint() const;
  const std::list<std::shared_ptr<ApiConnection>>& connections() const { return connections_; }
  // Queues `message` for `c`; drops the client when too much already waits for it.
  void send(const std::shared_ptr<ApiConnection>& c, const nlohmann::json& message);
  void send(ApiConnection& c, const nlohmann::json& message) {
    send(c.shared_from_this(), message);
  }

 private:
  struct Listener;
  // A log line a flood of clients would repeat: written at most every 10 s, saying how many
  // were left out since.
  class Quiet {
   public:
    // Whether to write it now; `left_out` is then how many were not written before it.
    bool now(std::size_t& left_out);

   private:
    bool written_ = false;
    std::chrono::steady_clock::time_point last_;
    std::size_t left_out_ = 0;
  };
  void accept(Listener& listener);
  void accept_failed(Listener& listener, const boost::system::error_code& ec);
  void add(boost::asio::generic::stream_protocol::socket socket, bool tcp);
  void expect_greeting(const std::shared_ptr<ApiConnection>& c);
  bool close_oldest_waiting();
  void read(const std::shared_ptr<ApiConnection>& c);
  void handle_line(const std::shared_ptr<ApiConnection>& c, const std::string& line);
  void authenticate(const std::shared_ptr<ApiConnection>& c, const ApiParse& parsed);
  void answered(const std::shared_ptr<ApiConnection>& c, nlohmann::json response);
  void flush(const std::shared_ptr<ApiConnection>& c);
  void drop(const std::shared_ptr<ApiConnection>& c, const std::string& why);
  void close_connection(const std::shared_ptr<ApiConnection>& c);
  std::string who(const ApiConnection& c) const;
  Quiet& quiet(const std::string& kind);  // by kind of message

  boost::asio::io_context& io_;
  std::ostream& log_;
  ApiServerLimits limits_;
  Handler handler_;
  boost::asio::local::stream_protocol::acceptor unix_acceptor_;
  boost::asio::ip::tcp::acceptor tcp_acceptor_;
  std::unique_ptr<Listener> unix_listener_, tcp_listener_;
  std::filesystem::path socket_path_;
  std::string tcp_token_;
  std::list<std::shared_ptr<ApiConnection>> connections_;
  std::size_t next_number_ = 1;
  std::map<std::string, Quiet> quiet_;
};

}  // namespace trunnion::host
