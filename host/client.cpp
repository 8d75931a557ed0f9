#include "host/client.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/write.hpp>
#include <cctype>
#include <chrono>
#include <istream>
#include <sstream>
#include <thread>

#include "host/api.hpp"
#include "host/api_token.hpp"
#include "host/daemon.hpp"
#include "host/text_escape.hpp"

namespace trunnion::host {

using nlohmann::json;
namespace asio = boost::asio;

namespace {

std::chrono::steady_clock::duration wall(double seconds) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(seconds));
}

}  // namespace

bool ApiClient::run_until_done(const bool& done) {
  io_.restart();
  if (timeout_s_ > 0) {
    io_.run_for(wall(timeout_s_));
  } else {
    io_.run();
  }
  if (done) return true;
  boost::system::error_code ignored;
  socket_.cancel(ignored);
  io_.restart();
  io_.run();  // the cancelled operation's handler
  return false;
}

bool ApiClient::connect(const std::filesystem::path& socket, std::string& error) {
  const std::filesystem::path path = socket.empty() ? default_socket_path() : socket;
  input_.consume(input_.size());
  pending_.clear();
  boost::system::error_code ec;
  socket_ = asio::generic::stream_protocol::socket(io_);
  bool done = false;
  socket_.async_connect(asio::local::stream_protocol::endpoint(path.string()),
                        [&](const boost::system::error_code& e) {
                          ec = e;
                          done = true;
                        });
  if (!run_until_done(done)) {
    error = fmt::format("cannot reach the daemon at {}: no answer within {} s", path.string(),
                        timeout_s_);
    return false;
  }
  if (ec) {
    error = fmt::format("cannot reach the daemon at {}: {} (is `trunnion serve` running?)",
                        path.string(), ec.message());
    return false;
  }
  return true;
}

bool ApiClient::connect_tcp(const std::string& where, const std::string& token,
                            std::string& error) {
  const std::optional<TcpListen> listen = parse_tcp_listen(where, error);
  if (!listen) {
    error = "--tcp " + error;
    return false;
  }
  input_.consume(input_.size());
  pending_.clear();
  boost::system::error_code ec;
  asio::ip::tcp::resolver resolver(io_);
  const auto endpoints = resolver.resolve(listen->address, std::to_string(listen->port), ec);
  asio::ip::tcp::socket s(io_);
  if (!ec) {
    bool done = false;
    asio::async_connect(s, endpoints,
                        [&](const boost::system::error_code& e, const asio::ip::tcp::endpoint&) {
                          ec = e;
                          done = true;
                        });
    io_.restart();
    if (timeout_s_ > 0) {
      io_.run_for(wall(timeout_s_));
    } else {
      io_.run();
    }
    if (!done) {
      boost::system::error_code ignored;
      s.close(ignored);
      io_.restart();
      io_.run();
      error = fmt::format("cannot reach the daemon at tcp {}: no answer within {} s", where,
                          timeout_s_);
      return false;
    }
  }
  if (ec) {
    error =
        fmt::format("cannot reach the daemon at tcp {}: {} (is `trunnion serve --tcp` running?)",
                    where, ec.message());
    return false;
  }
  socket_ = asio::generic::stream_protocol::socket(std::move(s));
  const std::optional<json> answer = call("auth", {{"token", token}}, error);
  if (!answer) return false;
  if (answer->contains("error")) {
    error = (*answer)["error"].value("message", "the daemon refused the token");
    return false;
  }
  return true;
}

bool connect_client(ApiClient& client, const ApiEndpoint& where, std::string& error) {
  if (where.tcp.empty()) return client.connect(where.socket, error);
  const std::optional<std::string> token = client_token(
      where.token_file.empty() ? default_token_file(default_state_dir()) : where.token_file, error);
  if (!token) return false;
  return client.connect_tcp(where.tcp, *token, error);
}

double call_timeout_s(const std::string& method) {
  for (const char* waits : {"gcode.script", "home", "jog", "temperature.set", "job.validate"}) {
    if (method == waits) return 900.0;
  }
  return 30.0;
}

bool ApiClient::has_message() const {
  if (!pending_.empty()) return true;
  const auto data = input_.data();
  return std::find(asio::buffers_begin(data), asio::buffers_end(data), '\n') !=
         asio::buffers_end(data);
}

std::optional<std::string> ApiClient::read_line(bool timed, std::string& error) {
  boost::system::error_code ec;
  std::size_t n = 0;
  bool done = false;
  asio::async_read_until(socket_, input_, '\n',
                         [&](const boost::system::error_code& e, std::size_t size) {
                           ec = e;
                           n = size;
                           done = true;
                         });
  const double timeout = timeout_s_;
  if (!timed) timeout_s_ = 0;
  const bool in_time = run_until_done(done);
  timeout_s_ = timeout;
  if (!in_time) {
    error = fmt::format(
        "no answer from the daemon within {} s (it may be busy or stuck; `--timeout S` waits "
        "longer)",
        timeout_s_);
    return std::nullopt;
  }
  if (ec) {
    error = ec == asio::error::eof ? "the daemon closed the connection" : ec.message();
    return std::nullopt;
  }
  std::string line(asio::buffers_begin(input_.data()),
                   asio::buffers_begin(input_.data()) + static_cast<std::ptrdiff_t>(n));
  input_.consume(n);
  return line;
}

std::optional<json> ApiClient::next_message(std::string& error) {
  if (!pending_.empty()) {
    json message = std::move(pending_.front());
    pending_.erase(pending_.begin());
    return message;
  }
  const std::optional<std::string> line = read_line(/*timed=*/false, error);
  if (!line) return std::nullopt;
  json message = json::parse(*line, nullptr, false);
  if (message.is_discarded()) {
    error = "the daemon sent something that is not JSON";
    return std::nullopt;
  }
  return message;
}

std::optional<json> ApiClient::call(const std::string& method, const json& params,
                                    std::string& error) {
  const long id = next_id_++;
  const std::string line =
      dump_json(json{{"id", id}, {"method", method}, {"params", params}}) + "\n";
  request_written_ = false;
  boost::system::error_code ec;
  bool done = false;
  asio::async_write(socket_, asio::buffer(line),
                    [&](const boost::system::error_code& e, std::size_t) {
                      ec = e;
                      done = true;
                    });
  if (!run_until_done(done)) {
    error = fmt::format("the daemon took no request within {} s", timeout_s_);
    return std::nullopt;
  }
  if (ec) {
    error = ec == asio::error::broken_pipe || ec == asio::error::connection_reset
                ? "the daemon closed the connection"
                : ec.message();
    return std::nullopt;
  }
  request_written_ = true;
  std::vector<json> notifications;
  while (true) {
    const std::optional<std::string> text = read_line(/*timed=*/true, error);
    if (!text) return std::nullopt;
    json message = json::parse(*text, nullptr, false);
    if (message.is_discarded()) {
      error = "the daemon sent something that is not JSON";
      return std::nullopt;
    }
    if (message.contains("id") && message["id"] == id) {
      for (json& m : notifications) pending_.push_back(std::move(m));
      return message;
    }
    notifications.push_back(std::move(message));
  }
}

bool reconnect_client(ApiClient& client, const ApiEndpoint& where, std::ostream& out,
                      std::ostream& err) {
  out << fmt::format("the daemon went away; reconnecting (for up to {} s)", where.reconnect_s)
      << std::endl;
  const auto give_up = std::chrono::steady_clock::now() + wall(where.reconnect_s);
  std::string error;
  while (true) {
    if (connect_client(client, where, error)) {
      out << "reconnected to the daemon" << std::endl;
      return true;
    }
    if (std::chrono::steady_clock::now() >= give_up) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  err << error << '\n';
  return false;
}

namespace {

std::string bar(double percent, int width = 30) {
  const int filled = static_cast<int>(std::clamp(percent, 0.0, 100.0) / 100.0 * width + 0.5);
  return "[" + std::string(static_cast<std::size_t>(filled), '#') +
         std::string(static_cast<std::size_t>(width - filled), '.') + "]";
}

double number(const json& j, const char* key) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : 0.0;
}

}  // namespace

std::string format_status(const json& s) {
  std::ostringstream out;
  out << "state: " << s.value("state", "?");
  const std::string reason = s.value("reason", "");
  if (!reason.empty()) out << " (" << reason << ")";
  out << '\n';
  if (s.contains("job") && s["job"].is_object()) {
    const json& j = s["job"];
    const double percent = number(j, "percent");
    out << fmt::format(
        "job: {}\n  layer {} of {} {} {:.1f}%  {} lines acknowledged, feature {}, tool T{}",
        j.value("path", ""), j.value("layer", 0), j.value("layers", 0), bar(percent), percent,
        j.value("lines_acknowledged", 0), j.value("feature", "-"), j.value("tool", 0));
    if (j.contains("eta_s")) out << fmt::format(", ETA {:.0f} s", number(j, "eta_s"));
    if (number(j, "heating_s") > 0) {
      out << fmt::format(" (heating {:.0f} s of it)", number(j, "heating_s"));
    }
    out << '\n';
  }
  if (s.contains("recovered") && s["recovered"].is_object()) {
    const json& r = s["recovered"];
    out << fmt::format("recovered job {}: `trunnion resume` continues after line {} (layer {})\n",
                       r.value("job", ""), r.value("resumes_after_line", 0), r.value("layer", 0));
    if (r.value("needs_homing", false)) {
      out << "  the board reset and lost its position: `trunnion home` first\n";
    }
  }
  if (s.contains("position") && s["position"].is_object()) {
    out << "position:";
    for (const char* axis : {"X", "Y", "Z", "A", "B", "C", "E"}) {
      const auto value = s["position"].find(axis);
      if (value != s["position"].end() && value->is_number()) {
        out << fmt::format(" {}:{:.3f}", axis, value->get<double>());
      } else if (value != s["position"].end() && value->is_string()) {
        out << " " << axis << ":" << value->get<std::string>();  // "unknown"
      }
    }
    if (s.contains("homed") && s["homed"].is_boolean() && !s["homed"].get<bool>()) {
      out << "  (not homed: `trunnion home` before moving)";
    }
    out << '\n';
  }
  if (s.contains("board_state") && s["board_state"].is_string()) {
    const std::string state = s["board_state"].get<std::string>();
    out << "grbl: " << state
        << (state.rfind("Alarm", 0) == 0 ? " (locked: `trunnion home` unlocks it)" : "") << '\n';
  }
  if (s.value("heaters", "") == "none") out << "heaters: none on this board\n";
  if (s.contains("temperatures") && s["temperatures"].is_object()) {
    out << "temperatures:";
    for (const auto& [heater, t] : s["temperatures"].items()) {
      out << " " << heater << ":";
      if (t.contains("actual") && t["actual"].is_number()) {
        out << fmt::format("{:.1f}", t["actual"].get<double>());
      } else {
        out << "?";
      }
      out << fmt::format("/{:.0f}", number(t, "target"));
    }
    out << '\n';
  }
  return out.str();
}

namespace {

std::string first_line(const std::string& text, std::size_t& more) {
  more = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
  return text.substr(0, text.find('\n'));
}

std::string format_job_list(const json& result) {
  std::ostringstream out;
  const json none = json::array();
  const json& jobs = result.contains("jobs") && result["jobs"].is_array() ? result["jobs"] : none;
  out << (jobs.empty() ? "no jobs in " : "jobs in ") << result.value("jobs_dir", "?") << '\n';
  for (const json& job : jobs) {
    const std::string state = job.value("validation", "?");
    out << fmt::format("  {:<24} {:<11}", job.value("name", "?"), state);
    if (state == "valid") {
      out << fmt::format(" {:.1f} s planned, {} layers, {} tool changes",
                         number(job, "planned_total_s"), job.value("layers", 0),
                         job.value("tool_changes", 0));
    } else if (state == "invalid") {
      std::size_t more = 0;
      out << ' ' << first_line(job.value("diagnostics", ""), more);
      if (more > 0) out << fmt::format(" (and {} more)", more);
    } else if (job.contains("error")) {
      out << ' ' << job.value("error", "");
    }
    out << '\n';
  }
  return out.str();
}

std::string format_validation(const json& result) {
  const std::string job = result.value("job", "?");
  if (result.value("validation", "") == "valid") {
    return fmt::format(
        "{}: valid, {:.1f} s planned, {} layers, {} moves, {} tool changes "
        "(checked in {:.2f} s)\n",
        job, number(result, "planned_total_s"), result.value("layers", 0), result.value("moves", 0),
        result.value("tool_changes", 0), number(result, "validation_s"));
  }
  return fmt::format("{}: does not plan:\n{}\n", job, result.value("diagnostics", ""));
}

}  // namespace

std::string format_answer(const std::string& method, const json& result) {
  std::ostringstream out;
  if (method == "status.query" || method == "status.subscribe") return format_status(result);
  if (method == "job.list") return format_job_list(result);
  if (method == "job.validate") return format_validation(result);
  if (result.is_object() && result.value("sent", "") == "M112") {
    out << "emergency stop sent (M112)";
    if (result.contains("state")) out << "; state: " << result.value("state", "");
    out << '\n';
    return out.str();
  }
  if (result.is_object() && result.contains("output") && result["output"].is_array()) {
    for (const json& line : result["output"]) {
      out << (line.is_string() ? line.get<std::string>() : dump_json(line)) << '\n';
    }
    out << "ok\n";
    return out.str();
  }
  if (method == "print.start") {
    out << fmt::format(
        "started {}: state {}, {}\n", result.value("job", "?"), result.value("state", "?"),
        result.value("validation", "") == "pre-validated" ? "validated before, streaming"
                                                          : "validating the whole job first");
    return out.str();
  }
  if (method == "info") {
    out << fmt::format("trunnion: profile {} (tilt {}), {} board; socket {}; jobs in {}\n",
                       result.value("profile", "?"), result.value("tilt_letter", "?"),
                       result.value("simulated", false) ? "simulated" : "serial",
                       result.value("socket", "?"), result.value("jobs_dir", "?"));
    return out.str();
  }
  if (method == "auth") return "authenticated\n";
  if (method == "status.unsubscribe") return "unsubscribed\n";
  if (result.is_object() && result.contains("state")) {
    out << "state: " << result.value("state", "?");
    if (result.contains("resumes_after_line")) {
      out << fmt::format(", resumes after line {}", result.value("resumes_after_line", 0));
    }
    if (result.value("board_reset", false)) out << " (the board had reset)";
    out << '\n';
    return out.str();
  }
  return dump_json(result, 2) + "\n";
}

int run_client(const ApiEndpoint& where, const std::string& method, const json& params,
               std::ostream& out, std::ostream& err, bool json_output) {
  ApiClient client;
  client.set_timeout(where.timeout_s > 0 ? where.timeout_s : 10.0);
  std::string error;
  if (!connect_client(client, where, error)) {
    err << error << '\n';
    return 2;
  }
  client.set_timeout(where.timeout_s > 0 ? where.timeout_s : call_timeout_s(method));
  const std::optional<json> answer = client.call(method, params, error);
  if (!answer) {
    err << method << ": " << error << '\n';
    return 2;
  }
  if (answer->contains("error")) {
    if (json_output) out << dump_json(*answer) << '\n';
    err << (*answer)["error"].value("message", "error") << '\n';
    return 1;
  }
  const json& result = (*answer)["result"];
  out << (json_output ? dump_json(result, 2) + "\n" : format_answer(method, result));
  return 0;
}

int watch_status(const ApiEndpoint& where, std::ostream& out, std::ostream& err, bool json_output) {
  ApiClient client;
  client.set_timeout(where.timeout_s > 0 ? where.timeout_s : 10.0);
  std::string error;
  if (!connect_client(client, where, error)) {
    err << error << '\n';
    return 2;
  }
  std::optional<json> answer = client.call("status.subscribe", json::object(), error);
  if (!answer || !answer->contains("result")) {
    err << "status.subscribe: " << error << '\n';
    return 2;
  }
  json status = (*answer)["result"];
  const auto show = [&] {
    out << (json_output ? dump_json(status) + "\n" : format_status(status)) << std::flush;
  };
  show();
  while (true) {
    std::optional<json> message = client.next_message(error);
    if (!message) {
      err << error << '\n';
      return 0;
    }
    if (message->value("method", "") != "status.update") continue;
    status.merge_patch((*message)["params"]);
    show();
  }
}

namespace {

// G1, M105, T0, g28 x: a letter G, M or T and a digit. The rest of the line is the board's.
bool is_gcode_line(const std::string& word) {
  if (word.size() < 2) return false;
  const char letter = static_cast<char>(std::toupper(static_cast<unsigned char>(word[0])));
  return (letter == 'G' || letter == 'M' || letter == 'T') &&
         std::isdigit(static_cast<unsigned char>(word[1]));
}

std::string trimmed(const std::string& text) {
  const std::size_t first = text.find_first_not_of(" \t");
  if (first == std::string::npos) return {};
  const std::size_t last = text.find_last_not_of(" \t\r");
  return text.substr(first, last - first + 1);
}

constexpr const char* kCommands =
    "status, jobs, validate JOB, print JOB, pause, resume, cancel, estop, reset, home [AXES], "
    "jog AXIS DIST [SPEED] [part], temp T0|T1|bed C, info, help, quit";

}  // namespace

ConsoleCommand parse_console_line(const std::string& line) {
  ConsoleCommand c;
  const std::string text = trimmed(line);
  std::istringstream words(text);
  std::string command;
  words >> command;
  if (command.empty() || command[0] == ';') return c;
  const auto raw = [&](std::string script) {
    script = trimmed(script);
    if (script.empty()) {
      c.error = "raw LINE (or !LINE): the line to send to the board as it is";
      return;
    }
    c.method = "gcode.script";
    c.params = {{"script", script}};
  };
  if (is_gcode_line(command)) {
    raw(text);
  } else if (command[0] == '!') {
    raw(text.substr(1));
  } else if (command == "raw") {
    raw(text.substr(3));
  } else if (command == "quit" || command == "exit") {
    c.quit = true;
  } else if (command == "help") {
    c.message = std::string("commands: ") + kCommands +
                ". G-code lines (G, M or T and a number, e.g. G28, M105, T1) go to the board; "
                "anything else the board should hear as it is: raw LINE or !LINE";
  } else if (command == "status") {
    c.method = "status.query";
  } else if (command == "info") {
    c.method = "info";
  } else if (command == "jobs") {
    c.method = "job.list";
  } else if (command == "validate" || command == "print") {
    std::string job;
    if (!(words >> job)) {
      c.error = command + " JOB: a job of the daemon's jobs directory (`jobs` lists them)";
      return c;
    }
    c.method = command == "print" ? "print.start" : "job.validate";
    c.params["job"] = job;
  } else if (command == "pause" || command == "resume" || command == "cancel") {
    c.method = "print." + command;
  } else if (command == "estop") {
    c.method = "emergency_stop";
  } else if (command == "reset") {
    c.method = "reset";
  } else if (command == "home") {
    std::string axes;
    words >> axes;
    c.method = "home";
    if (!axes.empty()) c.params["axes"] = axes;
  } else if (command == "jog") {
    std::string axis, frame;
    double distance = 0.0, speed = 0.0;
    if (!(words >> axis >> distance)) {
      c.error = "jog AXIS DIST [SPEED] [part]";
      return c;
    }
    c.method = "jog";
    c.params = {{"axis", axis}, {"distance", distance}};
    if (words >> speed) c.params["speed"] = speed;
    if (words >> frame) c.params["frame"] = frame;
  } else if (command == "temp") {
    std::string heater;
    double target = 0.0;
    if (!(words >> heater >> target)) {
      c.error = "temp T0|T1|bed C";
      return c;
    }
    c.method = "temperature.set";
    c.params = {{"heater", heater}, {"target", target}};
  } else {
    c.error = fmt::format(
        "unknown command '{}': not sent to the board. Commands: {}. G-code lines start with G, "
        "M or T and a number; `raw LINE` or `!LINE` sends any other line as it is",
        escape_invalid_utf8(command), kCommands);
  }
  return c;
}

void print_console_answer(const std::string& method, const json& answer, std::ostream& out,
                          std::ostream& err) {
  if (answer.contains("error")) {
    err << answer["error"].value("message", "error") << '\n';
  } else {
    out << format_answer(method, answer["result"]);
  }
}

const char* console_banner() {
  return "trunnion console: status, jobs, validate JOB, print JOB, pause, resume, cancel, estop, "
         "reset, home, jog, temp, help, quit; G-code lines (G28, M105, T1...) go to the board, "
         "`raw LINE` for anything else";
}

int run_console(const ApiEndpoint& where, std::istream& in, std::ostream& out, std::ostream& err) {
  ApiClient client;
  client.set_timeout(where.timeout_s > 0 ? where.timeout_s : 10.0);
  std::string error;
  if (!connect_client(client, where, error)) {
    err << error << '\n';
    return 2;
  }
  out << console_banner() << '\n';
  std::string line;
  while (out << "trunnion> " << std::flush, std::getline(in, line)) {
    const ConsoleCommand c = parse_console_line(line);
    if (c.quit) break;
    if (!c.message.empty()) out << c.message << '\n';
    if (!c.error.empty()) err << c.error << '\n';
    if (c.method.empty()) continue;
    client.set_timeout(where.timeout_s > 0 ? where.timeout_s : call_timeout_s(c.method));
    std::optional<json> answer = client.call(c.method, c.params, error);
    if (!answer) {
      // A request the daemon never saw goes again; one it may have run is not repeated.
      const bool unseen = !client.last_request_written();
      err << error << '\n';
      if (!reconnect_client(client, where, out, err)) return 2;
      if (!unseen) {
        err << "`" << trimmed(line) << "` may or may not have run: `status` tells\n";
        continue;
      }
      answer = client.call(c.method, c.params, error);
      if (!answer) {
        err << error << '\n';
        return 2;
      }
    }
    print_console_answer(c.method, *answer, out, err);
  }
  return 0;
}

}  // namespace trunnion::host
