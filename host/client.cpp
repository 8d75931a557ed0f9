#include "host/client.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/write.hpp>
#include <istream>
#include <sstream>

#include "host/api.hpp"
#include "host/api_token.hpp"
#include "host/daemon.hpp"

namespace trunnion::host {

using nlohmann::json;
namespace asio = boost::asio;

bool ApiClient::connect(const std::filesystem::path& socket, std::string& error) {
  const std::filesystem::path path = socket.empty() ? default_socket_path() : socket;
  boost::system::error_code ec;
  asio::local::stream_protocol::socket s(io_);
  s.connect(asio::local::stream_protocol::endpoint(path.string()), ec);
  if (ec) {
    error = fmt::format("cannot reach the daemon at {}: {} (is `trunnion serve` running?)",
                        path.string(), ec.message());
    return false;
  }
  socket_ = asio::generic::stream_protocol::socket(std::move(s));
  return true;
}

bool ApiClient::connect_tcp(const std::string& where, const std::string& token,
                            std::string& error) {
  const std::optional<TcpListen> listen = parse_tcp_listen(where, error);
  if (!listen) {
    error = "--tcp " + error;
    return false;
  }
  boost::system::error_code ec;
  asio::ip::tcp::resolver resolver(io_);
  const auto endpoints = resolver.resolve(listen->address, std::to_string(listen->port), ec);
  asio::ip::tcp::socket s(io_);
  if (!ec) asio::connect(s, endpoints, ec);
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

bool ApiClient::has_message() const {
  if (!pending_.empty()) return true;
  const auto data = input_.data();
  return std::find(asio::buffers_begin(data), asio::buffers_end(data), '\n') !=
         asio::buffers_end(data);
}

std::optional<json> ApiClient::next_message(std::string& error) {
  if (!pending_.empty()) {
    json message = std::move(pending_.front());
    pending_.erase(pending_.begin());
    return message;
  }
  boost::system::error_code ec;
  const std::size_t n = asio::read_until(socket_, input_, '\n', ec);
  if (ec) {
    error = ec == asio::error::eof ? "the daemon closed the connection" : ec.message();
    return std::nullopt;
  }
  std::string line(asio::buffers_begin(input_.data()),
                   asio::buffers_begin(input_.data()) + static_cast<std::ptrdiff_t>(n));
  input_.consume(n);
  json message = json::parse(line, nullptr, false);
  if (message.is_discarded()) {
    error = "the daemon sent something that is not JSON";
    return std::nullopt;
  }
  return message;
}

std::optional<json> ApiClient::call(const std::string& method, const json& params,
                                    std::string& error) {
  const long id = next_id_++;
  const std::string line = json{{"id", id}, {"method", method}, {"params", params}}.dump() + "\n";
  boost::system::error_code ec;
  asio::write(socket_, asio::buffer(line), ec);
  if (ec) {
    error = ec.message();
    return std::nullopt;
  }
  std::vector<json> notifications;
  while (true) {
    boost::system::error_code read_error;
    const std::size_t n = asio::read_until(socket_, input_, '\n', read_error);
    if (read_error) {
      error = read_error == asio::error::eof ? "the daemon closed the connection"
                                             : read_error.message();
      return std::nullopt;
    }
    std::string text(asio::buffers_begin(input_.data()),
                     asio::buffers_begin(input_.data()) + static_cast<std::ptrdiff_t>(n));
    input_.consume(n);
    json message = json::parse(text, nullptr, false);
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

int run_client(const ApiEndpoint& where, const std::string& method, const json& params,
               std::ostream& out, std::ostream& err) {
  ApiClient client;
  std::string error;
  if (!connect_client(client, where, error)) {
    err << error << '\n';
    return 2;
  }
  const std::optional<json> answer = client.call(method, params, error);
  if (!answer) {
    err << method << ": " << error << '\n';
    return 2;
  }
  if (answer->contains("error")) {
    err << (*answer)["error"].value("message", "error") << '\n';
    return 1;
  }
  const json& result = (*answer)["result"];
  if (method == "status.query") {
    out << format_status(result);
  } else if (method == "gcode.script" && result.contains("output")) {
    for (const json& line : result["output"]) out << line.get<std::string>() << '\n';
    out << "ok\n";
  } else {
    out << result.dump(2) << '\n';
  }
  return 0;
}

int watch_status(const ApiEndpoint& where, std::ostream& out, std::ostream& err) {
  ApiClient client;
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
  out << format_status(status) << std::flush;
  while (true) {
    std::optional<json> message = client.next_message(error);
    if (!message) {
      err << error << '\n';
      return 0;
    }
    if (message->value("method", "") != "status.update") continue;
    status.merge_patch((*message)["params"]);
    out << format_status(status) << std::flush;
  }
}

ConsoleCommand parse_console_line(const std::string& line) {
  ConsoleCommand c;
  std::istringstream words(line);
  std::string command;
  words >> command;
  if (command.empty()) return c;
  if (command == "quit" || command == "exit") {
    c.quit = true;
  } else if (command == "help") {
    c.message =
        "commands: status, print JOB, pause, resume, cancel, estop, reset, home [AXES], jog "
        "AXIS DIST [SPEED] [part], temp T0|T1|bed C, quit; other lines go to the board as "
        "G-code";
  } else if (command == "status") {
    c.method = "status.query";
  } else if (command == "print") {
    std::string job;
    words >> job;
    c.method = "print.start";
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
    c.method = "gcode.script";
    c.params = {{"script", line}};
  }
  return c;
}

void print_console_answer(const std::string& method, const json& answer, std::ostream& out,
                          std::ostream& err) {
  if (answer.contains("error")) {
    err << answer["error"].value("message", "error") << '\n';
  } else if (method == "status.query") {
    out << format_status(answer["result"]);
  } else if (method == "gcode.script" && answer["result"].contains("output")) {
    for (const json& l : answer["result"]["output"]) out << l.get<std::string>() << '\n';
    out << "ok\n";
  } else {
    out << answer["result"].dump() << '\n';
  }
}

const char* console_banner() {
  return "trunnion console: status, print JOB, pause, resume, cancel, estop, reset, home [AXES], "
         "jog AXIS DIST [SPEED] [part], temp HEATER C, help, quit; anything else is G-code";
}

int run_console(const ApiEndpoint& where, std::istream& in, std::ostream& out, std::ostream& err) {
  ApiClient client;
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
    const std::optional<json> answer = client.call(c.method, c.params, error);
    if (!answer) {
      err << error << '\n';
      return 2;
    }
    print_console_answer(c.method, *answer, out, err);
  }
  return 0;
}

}  // namespace trunnion::host
