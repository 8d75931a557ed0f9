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
  // Connecting, and each call, give up after this long with an error that says so; 0 waits
  // for ever. next_message() always waits (pushes come when something changes).
  void set_timeout(double seconds) { timeout_s_ = seconds; }
  double timeout() const { return timeout_s_; }
  // Connects to `socket` (default_socket_path() when empty); false with `error`.
  bool connect(const std::filesystem::path& socket, std::string& error);
  // Connects to the daemon's TCP listener at "[ADDRESS:]PORT" and authenticates with `token`;
  // false with `error` (unreachable, or the daemon refused the token).
  bool connect_tcp(const std::string& where, const std::string& token, std::string& error);
  // One request and its answer (notifications that arrive meanwhile are kept for
  // next_message()); nullopt with `error` when the link failed.
  std::optional<nlohmann::json> call(const std::string& method, const nlohmann::json& params,
                                     std::string& error);
  // Whether the last call's request was written whole: when it was not, the daemon never
  // saw it, and it is safe to send again after a reconnect.
  bool last_request_written() const { return request_written_; }
  // The next message the daemon sends (a status.update after status.subscribe).
  std::optional<nlohmann::json> next_message(std::string& error);
  // The socket's descriptor (to poll it), and whether a message is already read and waiting.
  int native_handle() { return socket_.native_handle(); }
  bool has_message() const;

 private:
  // Runs the loop until `done` or the timeout; on a timeout the socket's operations are
  // cancelled and false returned.
  bool run_until_done(const bool& done);
  // One line from the daemon, under the timeout when `timed`.
  std::optional<std::string> read_line(bool timed, std::string& error);

  boost::asio::io_context io_;
  boost::asio::generic::stream_protocol::socket socket_{io_};
  boost::asio::streambuf input_;
  std::vector<nlohmann::json> pending_;
  long next_id_ = 1;
  double timeout_s_ = 30.0;
  bool request_written_ = false;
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
  // How long a call may wait for its answer; 0: call_timeout_s() of its method.
  double timeout_s = 0.0;
  // How long the console tries to reach a daemon that went away before it gives up.
  double reconnect_s = 60.0;
};
bool connect_client(ApiClient& client, const ApiEndpoint& where, std::string& error);

// The default wait for a method's answer: 30 s, and 900 s for those that wait for the board
// or a validation (gcode.script, home, jog, temperature.set, job.validate).
double call_timeout_s(const std::string& method);

// One request; prints the answer (or the error) and returns the exit status: 0 on a result,
// 1 on an error answer, 2 when the daemon cannot be reached or does not answer in time.
// `json_output`: the result as JSON (for scripts) instead of text for a person.
int run_client(const ApiEndpoint& where, const std::string& method, const nlohmann::json& params,
               std::ostream& out, std::ostream& err, bool json_output = false);

// An answer's result for a person: job lists and validations as lines, a state as `state: X`,
// G-code output and `ok`.
std::string format_answer(const std::string& method, const nlohmann::json& result);

// `trunnion status --watch`: the status, then every change, until the daemon goes away; with
// `json_output` each as one JSON line.
int watch_status(const ApiEndpoint& where, std::ostream& out, std::ostream& err,
                 bool json_output = false);

// After the daemon went away: `client` connected again within where.reconnect_s, trying
// every 0.2 s; false, having said so on `err`, when it stays away.
bool reconnect_client(ApiClient& client, const ApiEndpoint& where, std::ostream& out,
                      std::ostream& err);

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

// `trunnion console`: commands (status, jobs, validate, print, pause, resume, cancel, estop,
// home, jog, temp, help, quit) and G-code lines (G, M, T, or `raw LINE`) from `in`, one per
// line. When the daemon goes away it reconnects (where.reconnect_s).
int run_console(const ApiEndpoint& where, std::istream& in, std::ostream& out, std::ostream& err);

}  // namespace trunnion::host
