// What the tests that stream to trunnion-simboard over a real pty share: the port, reopened
// at the same path after the board's disconnect fault, and the board's --log read back.
#pragma once

#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hal/serial_port.hpp"

namespace trunnion::test {

// The pty at `path` through libserialport; reopen() is what a session's reconnect_with()
// calls (trunnion-simboard puts a new pty there a second after the old one went). Old ports
// stay alive for handlers still pending on them.
struct SimboardPort {
  SimboardPort(boost::asio::io_context& io, std::filesystem::path path)
      : io(io), path(std::move(path)) {
    ports.push_back(hal::SerialPort::open(io, this->path.string(), 115200));
  }
  hal::SerialPort& current() { return *ports.back(); }
  hal::ByteStream* reopen() {
    try {
      ports.push_back(hal::SerialPort::open(io, path.string(), 115200));
      return ports.back().get();
    } catch (const std::exception&) {
      return nullptr;
    }
  }
  std::function<hal::ByteStream*()> reopener() {
    return [this] { return reopen(); };
  }
  void close() {
    for (auto& port : ports) port->close();
  }

  boost::asio::io_context& io;
  std::filesystem::path path;
  std::vector<std::unique_ptr<hal::SerialPort>> ports;
};

// One line of trunnion-simboard's --log: `time \t N<k> or - \t command \t position`.
struct SimboardLogEntry {
  std::string number;
  std::string command;
};

inline std::vector<SimboardLogEntry> read_simboard_log(const std::filesystem::path& log) {
  std::vector<SimboardLogEntry> entries;
  std::ifstream in(log);
  std::string line;
  while (std::getline(in, line)) {
    const std::size_t a = line.find('\t');
    const std::size_t b = line.find('\t', a + 1);
    const std::size_t c = line.find('\t', b + 1);
    entries.push_back({line.substr(a + 1, b - a - 1), line.substr(b + 1, c - b - 1)});
  }
  return entries;
}

// Every command exactly once, in order: what the board's log must hold after a stream.
inline void expect_log_holds(const std::vector<SimboardLogEntry>& entries,
                             const std::vector<std::string>& commands) {
  ASSERT_EQ(entries.size(), commands.size());
  for (std::size_t i = 0; i < commands.size(); ++i) {
    ASSERT_EQ(entries[i].command, commands[i]) << "entry " << i;
  }
}

}  // namespace trunnion::test
