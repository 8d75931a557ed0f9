#include "host/client.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <boost/asio/read_until.hpp>
#include <boost/asio/write.hpp>
#include <istream>
#include <sstream>

#include "host/daemon.hpp"

namespace trunnion::host {

using nlohmann::json;
namespace asio = boost::asio;

bool ApiClient::connect(const std::filesystem::path& socket, std::string& error) {
  const std::filesystem::path path = socket.empty() ? default_socket_path() : socket;
  boost::system::error_code ec;
  socket_.connect(asio::local::stream_protocol::endpoint(path.string()), ec);
  if (ec) {
    error = fmt::format("cannot reach the daemon at {}: {} (is `trunnion serve` running?)",
                        path.string(), ec.message());
    return false;
  }
  return true;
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
    out << '\n';
  }
  if (s.contains("recovered") && s["recovered"].is_object()) {
    const json& r = s["recovered"];
    out << fmt::format("recovered job {}: `trunnion resume` continues after line {} (layer {})\n",
                       r.value("job", ""), r.value("resumes_after_line", 0), r.value("layer", 0));
  }
  if (s.contains("position") && s["position"].is_object()) {
    out << "position:";
    for (const char* axis : {"X", "Y", "Z", "A", "B", "C", "E"}) {
      const auto value = s["position"].find(axis);
      if (value != s["position"].end() && value->is_number()) {
        out << fmt::format(" {}:{:.3f}", axis, value->get<double>());
      }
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

int run_client(const std::filesystem::path& socket, const std::string& method, const json& params,
               std::ostream& out, std::ostream& err) {
  ApiClient client;
  std::string error;
  if (!client.connect(socket, error)) {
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

int watch_status(const std::filesystem::path& socket, std::ostream& out, std::ostream& err) {
  ApiClient client;
  std::string error;
  if (!client.connect(socket, error)) {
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

int run_console(const std::filesystem::path& socket, std::istream& in, std::ostream& out,
                std::ostream& err) {
  ApiClient client;
  std::string error;
  if (!client.connect(socket, error)) {
    err << error << '\n';
    return 2;
  }
  out << "trunnion console: status, print JOB, pause, resume, cancel, estop, reset, home [AXES], "
         "jog AXIS DIST [SPEED] [part], temp HEATER C, help, quit; anything else is G-code\n";
  std::string line;
  while (out << "trunnion> " << std::flush, std::getline(in, line)) {
    std::istringstream words(line);
    std::string command;
    words >> command;
    if (command.empty()) continue;
    std::string method;
    json params = json::object();
    if (command == "quit" || command == "exit") break;
    if (command == "help") {
      out << "commands: status, print JOB, pause, resume, cancel, estop, reset, home [AXES], jog "
             "AXIS DIST [SPEED] [part], temp T0|T1|bed C, quit; other lines go to the board as "
             "G-code\n";
      continue;
    }
    if (command == "status") {
      method = "status.query";
    } else if (command == "print") {
      std::string job;
      words >> job;
      method = "print.start";
      params["job"] = job;
    } else if (command == "pause" || command == "resume" || command == "cancel") {
      method = "print." + command;
    } else if (command == "estop") {
      method = "emergency_stop";
    } else if (command == "reset") {
      method = "reset";
    } else if (command == "home") {
      std::string axes;
      words >> axes;
      method = "home";
      if (!axes.empty()) params["axes"] = axes;
    } else if (command == "jog") {
      std::string axis, frame;
      double distance = 0.0, speed = 0.0;
      if (!(words >> axis >> distance)) {
        err << "jog AXIS DIST [SPEED] [part]\n";
        continue;
      }
      method = "jog";
      params = {{"axis", axis}, {"distance", distance}};
      if (words >> speed) params["speed"] = speed;
      if (words >> frame) params["frame"] = frame;
    } else if (command == "temp") {
      std::string heater;
      double target = 0.0;
      if (!(words >> heater >> target)) {
        err << "temp T0|T1|bed C\n";
        continue;
      }
      method = "temperature.set";
      params = {{"heater", heater}, {"target", target}};
    } else {
      method = "gcode.script";
      params = {{"script", line}};
    }
    const std::optional<json> answer = client.call(method, params, error);
    if (!answer) {
      err << error << '\n';
      return 2;
    }
    if (answer->contains("error")) {
      err << (*answer)["error"].value("message", "error") << '\n';
    } else if (method == "status.query") {
      out << format_status((*answer)["result"]);
    } else if (method == "gcode.script" && (*answer)["result"].contains("output")) {
      for (const json& l : (*answer)["result"]["output"]) out << l.get<std::string>() << '\n';
      out << "ok\n";
    } else {
      out << (*answer)["result"].dump() << '\n';
    }
  }
  return 0;
}

}  // namespace trunnion::host
