#include "host/console_terminal.hpp"

#include <editline/readline.h>
#include <fmt/format.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <iostream>
#include <sstream>

#include "host/daemon.hpp"

namespace trunnion::host {

using nlohmann::json;

std::filesystem::path console_history_path() {
  return default_state_dir() / "console_history";
}

std::string live_status_line(const json& before, const json& after) {
  std::string out;
  const auto add = [&out](const std::string& part) { out += (out.empty() ? "" : "; ") + part; };
  const std::string state = after.value("state", "");
  if (state != before.value("state", "")) {
    const std::string reason = after.value("reason", "");
    add("state: " + state + (reason.empty() ? "" : " (" + reason + ")"));
  }
  const json none = json::object();
  const json& job = after.contains("job") && after["job"].is_object() ? after["job"] : none;
  const json& was = before.contains("job") && before["job"].is_object() ? before["job"] : none;
  if (!job.empty() && job.value("layer", 0) != was.value("layer", 0)) {
    const double percent =
        job.contains("percent") && job["percent"].is_number() ? job["percent"].get<double>() : 0.0;
    const int filled = static_cast<int>(std::clamp(percent, 0.0, 100.0) / 100.0 * 20.0 + 0.5);
    std::string part =
        fmt::format("layer {} of {} [{}{}] {:.1f}%", job.value("layer", 0), job.value("layers", 0),
                    std::string(static_cast<std::size_t>(filled), '#'),
                    std::string(static_cast<std::size_t>(20 - filled), '.'), percent);
    if (job.contains("eta_s") && job["eta_s"].is_number()) {
      part += fmt::format(", ETA {:.0f} s", job["eta_s"].get<double>());
    }
    add(part);
  }
  const int errors = after.value("board_errors", 0);
  if (errors > before.value("board_errors", 0)) add(fmt::format("board errors: {}", errors));
  return out;
}

namespace {

constexpr const char* kPrompt = "trunnion> ";

// libedit's callback interface hands complete lines to a plain function.
std::deque<std::string> typed;
bool end_of_input = false;

void on_line(char* line) {
  if (!line) {
    end_of_input = true;
    return;
  }
  if (*line) add_history(line);
  typed.emplace_back(line);
  std::free(line);
}

// Prints `text` on its own line above the prompt, then redraws the prompt and what was typed.
void print_above(const std::string& text) {
  std::fputs("\r\033[K", stdout);
  std::fputs(text.c_str(), stdout);
  std::fputs("\n", stdout);
  std::fflush(stdout);
  rl_on_new_line();
  rl_forced_update_display();
}

}  // namespace

int run_terminal_console(const ApiEndpoint& where, std::ostream& err) {
  ApiClient client;
  client.set_timeout(where.timeout_s > 0 ? where.timeout_s : 10.0);
  std::string error;
  if (!connect_client(client, where, error)) {
    err << error << '\n';
    return 2;
  }
  std::optional<json> subscribed = client.call("status.subscribe", json::object(), error);
  if (!subscribed || !subscribed->contains("result")) {
    err << "status.subscribe: " << error << '\n';
    return 2;
  }
  json status = (*subscribed)["result"];
  // The daemon went away (restarted): connect and subscribe again, or give up.
  const auto reconnect = [&]() -> bool {
    std::ostringstream said, problems;
    const bool back = reconnect_client(client, where, said, problems);
    if (back) {
      client.set_timeout(where.timeout_s > 0 ? where.timeout_s : 10.0);
      subscribed = client.call("status.subscribe", json::object(), error);
      if (subscribed && subscribed->contains("result")) {
        const json after = (*subscribed)["result"];
        const std::string changed = live_status_line(status, after);
        status = after;
        if (!changed.empty()) said << changed << '\n';
      } else {
        problems << "status.subscribe: " << error << '\n';
      }
    }
    std::string text = said.str() + problems.str();
    while (!text.empty() && text.back() == '\n') text.pop_back();
    if (!text.empty()) print_above(text);
    return back && subscribed && subscribed->contains("result");
  };

  const std::filesystem::path history = console_history_path();
  std::error_code ec;
  std::filesystem::create_directories(history.parent_path(), ec);
  using_history();
  stifle_history(1000);
  read_history(history.c_str());  // none yet is fine

  std::cout << console_banner() << '\n' << format_status(status) << std::flush;
  typed.clear();
  end_of_input = false;
  rl_callback_handler_install(kPrompt, on_line);
  int exit_status = 0;
  bool quit = false;
  while (!quit && !end_of_input) {
    // Pushes read while waiting for an answer are already in the client.
    while (client.has_message()) {
      std::optional<json> message = client.next_message(error);
      if (!message) break;
      if (message->value("method", "") != "status.update") continue;
      json after = status;
      after.merge_patch((*message)["params"]);
      const std::string line = live_status_line(status, after);
      status = std::move(after);
      if (!line.empty()) print_above(line);
    }
    pollfd fds[2] = {{STDIN_FILENO, POLLIN, 0}, {client.native_handle(), POLLIN, 0}};
    if (::poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      break;
    }
    if (fds[1].revents & (POLLIN | POLLHUP | POLLERR)) {
      std::optional<json> message = client.next_message(error);
      if (!message) {
        print_above(error);
        if (reconnect()) continue;
        exit_status = 2;
        break;
      }
      if (message->value("method", "") == "status.update") {
        json after = status;
        after.merge_patch((*message)["params"]);
        const std::string line = live_status_line(status, after);
        status = std::move(after);
        if (!line.empty()) print_above(line);
      }
    }
    if (!(fds[0].revents & (POLLIN | POLLHUP))) continue;
    rl_callback_read_char();
    if (typed.empty()) continue;
    // The prompt stays away while the answers print; it comes back with the next install.
    rl_callback_handler_remove();
    while (!typed.empty() && !quit) {
      const std::string line = std::move(typed.front());
      typed.pop_front();
      const ConsoleCommand c = parse_console_line(line);
      if (c.quit) {
        quit = true;
        break;
      }
      if (!c.message.empty()) std::cout << c.message << '\n';
      if (!c.error.empty()) std::cerr << c.error << '\n';
      if (c.method.empty()) continue;
      client.set_timeout(where.timeout_s > 0 ? where.timeout_s : call_timeout_s(c.method));
      std::optional<json> answer = client.call(c.method, c.params, error);
      if (!answer) {
        // A request the daemon never saw goes again; one it may have run is not repeated.
        const bool unseen = !client.last_request_written();
        std::cerr << error << '\n';
        if (!reconnect()) {
          exit_status = 2;
          quit = true;
          break;
        }
        if (!unseen) {
          std::cerr << "`" << line << "` may or may not have run: `status` tells\n";
          continue;
        }
        answer = client.call(c.method, c.params, error);
        if (!answer) {
          std::cerr << error << '\n';
          exit_status = 2;
          quit = true;
          break;
        }
      }
      std::ostringstream out, problems;
      print_console_answer(c.method, *answer, out, problems);
      std::cout << out.str() << std::flush;
      std::cerr << problems.str() << std::flush;
    }
    if (!quit) rl_callback_handler_install(kPrompt, on_line);
  }
  rl_callback_handler_remove();
  std::cout << '\n';
  if (write_history(history.c_str()) == 0) ::chmod(history.c_str(), 0600);
  return exit_status;
}

}  // namespace trunnion::host
