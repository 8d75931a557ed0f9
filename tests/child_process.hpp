// A child process for tests that run the executables (trunnion-simboard, trunnion serve):
// killed and reaped when it goes out of scope, whatever the test did.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

namespace trunnion::test {

// A child process killed and reaped when this goes out of scope, whatever the test did.
class ChildProcess {
 public:
  explicit ChildProcess(std::vector<std::string> arguments) {
    pid_ = fork();
    if (pid_ == 0) {
      std::vector<char*> argv;
      for (std::string& a : arguments) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  ~ChildProcess() { stop(); }
  // Terminates the child (SIGTERM, the board flushes and removes its link) and reaps it.
  int stop() {
    if (pid_ <= 0) return status_;
    kill(pid_, SIGTERM);
    waitpid(pid_, &status_, 0);
    pid_ = -1;
    return status_;
  }
  // SIGKILL: the child gets no chance to clean up (a crash, `kill -9`).
  void kill_hard() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, &status_, 0);
    pid_ = -1;
  }
  bool running() const { return pid_ > 0 && waitpid(pid_, nullptr, WNOHANG) == 0; }
  // Waits up to `limit` for the child to exit by itself; returns its exit code, or -1 when
  // it had to be killed.
  int wait_for_exit(std::chrono::milliseconds limit) {
    const auto give_up = std::chrono::steady_clock::now() + limit;
    while (pid_ > 0 && std::chrono::steady_clock::now() < give_up) {
      if (waitpid(pid_, &status_, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    stop();
    return -1;
  }

 private:
  pid_t pid_ = -1;
  int status_ = 0;
};

// Waits for trunnion-simboard's pty link: the board is another process, so this is the one
// wall-clock wait.
inline bool wait_for_link(const std::filesystem::path& link, const ChildProcess& board) {
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (!std::filesystem::exists(link) && std::chrono::steady_clock::now() < give_up &&
         board.running()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return std::filesystem::exists(link);
}

}  // namespace trunnion::test
