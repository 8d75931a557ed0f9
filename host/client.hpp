// The operator's side of the API socket: `trunnion status`, `print`, `pause`... are each one
// request to the daemon (docs/api.md) and its answer, printed for a person.
#pragma once

#include <boost/asio/generic/stream_protocol.hpp>
#include <boost/asio/io_context.hpp>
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
  // Connects to the daemon's TCP listener at "[ADDRESS:]PORT" and authenticates with `token`;
  // false with `error` (unreachable, or the daemon refused the token).
  bool connect_tcp(const std::string& where, const std::string& token, std::string& error);
  // One request and its answer (notifications that arrive meanwhile are kept for
  // next_message()); nullopt with `error` when the link failed.
  std::optional<nlohmann::json> call(const std::string& method, const nlohmann::json& params,
                                     std::string& error);
  // The next message the daemon sends (a status.update after status.subscribe).
  std::optional<nlohmann::json> next_message(std::string& error);
  // The socket's descriptor (to poll it), and whether a message is already read and waiting.
  int native_handle() { return socket_.native_handle(); }
  bool has_message() const;

 private:
  boost::asio::io_context io_;
  boost::asio::generic::stream_protocol::socket socket_{io_};
  boost::asio::streambuf input_;
  std::vector<nlohmann::json> pending_;
  long next_id_ = 1;
};

// Status for a person: state, job progress with a bar, position, temperatures.
std::string format_status(const nlohmann::json& status);

// Where a command-line client connects: the unix socket (default_socket_path() when empty), or
// the TCP listener when `tcp` is set, with the token from $TRUNNION_API_TOKEN or `token_file`
// (the daemon's STATE_DIR/api_token when empty).
struct ApiEndpoint {
  std::filesystem::path socket;
  std::string tcp;
  std::filesystem::path token_file;
};
bool connect_client(ApiClient& client, const ApiEndpoint& where, std::string& error);

// One request; prints the answer (or the error) and returns the exit status: 0 on a result,
// 1 on an error answer, 2 when the daemon cannot be reached.
int run_client(const ApiEndpoint& where, const std::string& method, const nlohmann::json& params,
               std::ostream& out, std::ostream& err);

// `trunnion status --watch`: the status, then every change, until the job ends or the
// daemon goes away.
int watch_status(const ApiEndpoint& where, std::ostream& out, std::ostream& err);

// One console line: the request it makes (method empty when none), or a text to print, or quit.
struct ConsoleCommand {
  std::string method;
  nlohmann::json params = nlohmann::json::object();
  std::string message;  // help text, for `out`
  std::string error;    // a usage error, for `err`
  bool quit = false;
};
ConsoleCommand parse_console_line(const std::string& line);
// An answer to a console command, for a person.
void print_console_answer(const std::string& method, const nlohmann::json& answer,
                          std::ostream& out, std::ostream& err);
const char* console_banner();

// `trunnion console`: commands (status, print, pause, resume, cancel, estop, home, jog, temp,
// help, quit) and raw G-code from `in`, one per line.
int run_console(const ApiEndpoint& where, std::istream& in, std::ostream& out, std::ostream& err);

}  // namespace trunnion::host
