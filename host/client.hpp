// The operator's side of the API socket: `trunnion status`, `print`, `pause`... are each one
// request to the daemon (docs/api.md) and its answer, printed for a person.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/streambuf.hpp>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>

namespace trunnion::host {

class ApiClient {
 public:
  // Connects to `socket` (default_socket_path() when empty); false with `error`.
  bool connect(const std::filesystem::path& socket, std::string& error);
  // One request and its answer (notifications that arrive meanwhile are kept for
  // next_message()); nullopt with `error` when the link failed.
  std::optional<nlohmann::json> call(const std::string& method, const nlohmann::json& params,
                                     std::string& error);
  // The next message the daemon sends (a status.update after status.subscribe).
  std::optional<nlohmann::json> next_message(std::string& error);

 private:
  boost::asio::io_context io_;
  boost::asio::local::stream_protocol::socket socket_{io_};
  boost::asio::streambuf input_;
  std::vector<nlohmann::json> pending_;
  long next_id_ = 1;
};

// Status for a person: state, job progress with a bar, position, temperatures.
std::string format_status(const nlohmann::json& status);

// One request; prints the answer (or the error) and returns the exit status: 0 on a result,
// 1 on an error answer, 2 when the daemon cannot be reached.
int run_client(const std::filesystem::path& socket, const std::string& method,
               const nlohmann::json& params, std::ostream& out, std::ostream& err);

// `trunnion status --watch`: the status, then every change, until the job ends or the
// daemon goes away.
int watch_status(const std::filesystem::path& socket, std::ostream& out, std::ostream& err);

// `trunnion console`: commands (status, print, pause, resume, cancel, estop, home, jog, temp,
// help, quit) and raw G-code from `in`, one per line.
int run_console(const std::filesystem::path& socket, std::istream& in, std::ostream& out,
                std::ostream& err);

}  // namespace trunnion::host
