// The daemon's TCP listener: off by default, loopback unless told otherwise, and a connection
// that does not give the token first is refused and closed. Over a real TCP socket.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/stat.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

#include "host/api.hpp"
#include "host/api_token.hpp"
#include "host/client.hpp"
#include "host/daemon.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

namespace asio = boost::asio;
using nlohmann::json;

TEST(ApiToken, EqualOnlyWhenEveryByteAndTheLengthMatch) {
  EXPECT_TRUE(tokens_equal("0123abcd", "0123abcd"));
  EXPECT_FALSE(tokens_equal("0123abce", "0123abcd"));
  EXPECT_FALSE(tokens_equal("1123abcd", "0123abcd"));
  EXPECT_FALSE(tokens_equal("0123abc", "0123abcd"));
  EXPECT_FALSE(tokens_equal("0123abcd0", "0123abcd"));
  EXPECT_FALSE(tokens_equal("", "0123abcd"));
  // A daemon without a token accepts nobody, not the empty token.
  EXPECT_FALSE(tokens_equal("", ""));
  EXPECT_FALSE(tokens_equal(std::string_view("0123\0bcd", 8), "0123"));
}

TEST(ApiToken, GeneratedTokensAreLongAndDiffer) {
  const std::string a = generate_token(), b = generate_token();
  EXPECT_EQ(a.size(), 64u);
  EXPECT_EQ(a.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_NE(a, b);
}

TEST(TcpListen, ParsesPortAddressAndBracketedIpv6) {
  std::string error;
  std::optional<TcpListen> only_port = parse_tcp_listen("7125", error);
  ASSERT_TRUE(only_port) << error;
  EXPECT_EQ(only_port->address, "127.0.0.1");
  EXPECT_EQ(only_port->port, 7125);
  std::optional<TcpListen> any = parse_tcp_listen("0.0.0.0:80", error);
  ASSERT_TRUE(any) << error;
  EXPECT_EQ(any->address, "0.0.0.0");
  EXPECT_EQ(any->port, 80);
  std::optional<TcpListen> v6 = parse_tcp_listen("[::1]:65535", error);
  ASSERT_TRUE(v6) << error;
  EXPECT_EQ(v6->address, "::1");
  EXPECT_EQ(v6->port, 65535);
  for (const char* bad :
       {"", "65536", "x", ":80", "::1:80", "[::1]", "[::1]80", "1.2.3.4:", "-1", "123456"}) {
    EXPECT_FALSE(parse_tcp_listen(bad, error)) << bad;
    EXPECT_NE(error.find("expected PORT, ADDRESS:PORT"), std::string::npos) << error;
  }
}

// The token from a named file or the environment; otherwise generated, 0600, and kept.
TEST(ApiToken, GeneratedIntoA0600FileAndReused) {
  testing::ScratchDirectory scratch;
  ::unsetenv(api_token_env);
  const auto file = default_token_file(scratch.path() / "state");
  std::string source, error;
  const std::optional<std::string> first = daemon_token(std::nullopt, file, source, error);
  ASSERT_TRUE(first) << error;
  EXPECT_EQ(source, file.string());
  struct stat st {};
  ASSERT_EQ(::stat(file.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  EXPECT_EQ(daemon_token(std::nullopt, file, source, error), first);
  EXPECT_EQ(client_token(file, error), first);

  const auto named = scratch.path() / "token";
  std::ofstream(named) << "s3cret\n";
  EXPECT_EQ(daemon_token(named, file, source, error), "s3cret");
  EXPECT_FALSE(daemon_token(scratch.path() / "missing", file, source, error));
  EXPECT_NE(error.find("missing: cannot read the API token"), std::string::npos) << error;
  std::ofstream(named, std::ios::trunc) << "\n";
  EXPECT_FALSE(daemon_token(named, file, source, error));
  EXPECT_NE(error.find("token:1: the API token is empty"), std::string::npos) << error;

  ::setenv(api_token_env, "from-env", 1);
  EXPECT_EQ(daemon_token(named, file, source, error), "from-env");
  EXPECT_EQ(client_token(scratch.path() / "missing", error), "from-env");
  ::unsetenv(api_token_env);
}

class ServeTcp : public ::testing::Test {
 protected:
  void start(DaemonOptions options) {
    options = testing::simulated_daemon_options(scratch.path(), std::move(options));
    daemon =
        std::make_unique<Daemon>(io, testing::shipped_profile("bc-table-reference"), options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io.run(); });
  }
  void SetUp() override { ::unsetenv(api_token_env); }
  void TearDown() override {
    if (daemon) boost::asio::post(io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
    daemon.reset();
  }
  std::string port() const { return std::to_string(daemon->tcp_endpoint()->port()); }

  // A raw TCP connection: send lines, read answers, see the daemon close it.
  struct Raw {
    asio::io_context io;
    asio::ip::tcp::socket socket{io};
    asio::streambuf input;
    bool connect(const asio::ip::tcp::endpoint& to) {
      boost::system::error_code ec;
      socket.connect(to, ec);
      return !ec;
    }
    void send(const json& message) {
      const std::string line = message.dump() + "\n";
      asio::write(socket, asio::buffer(line));
    }
    // The next line, or nullopt once the daemon closed the connection.
    std::optional<json> read() {
      boost::system::error_code ec;
      const std::size_t n = asio::read_until(socket, input, '\n', ec);
      if (ec) return std::nullopt;
      std::string line(asio::buffers_begin(input.data()),
                       asio::buffers_begin(input.data()) + static_cast<std::ptrdiff_t>(n));
      input.consume(n);
      return json::parse(line);
    }
  };

  testing::ScratchDirectory scratch;
  asio::io_context io;
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  std::string error;
};

TEST_F(ServeTcp, OffByDefault) {
  start(DaemonOptions{});
  EXPECT_FALSE(daemon->tcp_endpoint());
  EXPECT_FALSE(std::filesystem::exists(default_token_file(scratch.path() / "state")));
}

TEST_F(ServeTcp, LoopbackByDefaultAndRefusedWithoutTheToken) {
  DaemonOptions options;
  options.tcp = "0";  // any free port, on the default address
  start(options);
  ASSERT_TRUE(daemon->tcp_endpoint());
  EXPECT_EQ(daemon->tcp_endpoint()->address().to_string(), "127.0.0.1");
  const auto token_file = default_token_file(scratch.path() / "state");
  std::string token = client_token(token_file, error).value_or("");
  ASSERT_EQ(token.size(), 64u) << error;

  // No token: the first request is answered with a refusal and the connection closes.
  Raw bare;
  ASSERT_TRUE(bare.connect(*daemon->tcp_endpoint()));
  bare.send({{"id", 1}, {"method", "status.query"}});
  std::optional<json> answer = bare.read();
  ASSERT_TRUE(answer);
  EXPECT_EQ((*answer)["id"], 1);
  EXPECT_EQ((*answer)["error"]["code"], -32000);
  EXPECT_NE((*answer)["error"]["message"].get<std::string>().find("authenticate first"),
            std::string::npos);
  EXPECT_FALSE(answer->contains("result"));
  EXPECT_FALSE(bare.read()) << "the connection stays open";

  // A wrong token (one character off): refused and closed; later lines get nothing.
  Raw wrong;
  ASSERT_TRUE(wrong.connect(*daemon->tcp_endpoint()));
  std::string off = token;
  off.back() = off.back() == '0' ? '1' : '0';
  wrong.send({{"id", "a"}, {"method", "auth"}, {"params", {{"token", off}}}});
  boost::system::error_code ignored;
  answer = wrong.read();
  ASSERT_TRUE(answer);
  EXPECT_NE((*answer)["error"]["message"].get<std::string>().find("wrong token"),
            std::string::npos);
  EXPECT_FALSE(wrong.read());

  // Not JSON first: refused too.
  Raw garbage;
  ASSERT_TRUE(garbage.connect(*daemon->tcp_endpoint()));
  asio::write(garbage.socket, asio::buffer(std::string("{\"method\": \"info\"\n")), ignored);
  answer = garbage.read();
  ASSERT_TRUE(answer);
  EXPECT_EQ((*answer)["error"]["code"], -32000);
  EXPECT_FALSE(garbage.read());

  // The right token: the same protocol as on the unix socket.
  Raw good;
  ASSERT_TRUE(good.connect(*daemon->tcp_endpoint()));
  good.send({{"id", 7}, {"method", "auth"}, {"params", {{"token", token}}}});
  answer = good.read();
  ASSERT_TRUE(answer);
  EXPECT_EQ((*answer)["id"], 7);
  EXPECT_TRUE((*answer)["result"]["authenticated"].get<bool>());
  good.send({{"id", 8}, {"method", "info"}});
  answer = good.read();
  ASSERT_TRUE(answer);
  EXPECT_EQ((*answer)["result"]["profile"], "bc-table-reference");
  good.send({{"id", 9}, {"method", "jog"}, {"params", {{"axis", "X"}}}});
  answer = good.read();
  ASSERT_TRUE(answer);
  EXPECT_EQ((*answer)["error"]["code"], -32602) << "errors after auth are the API's own";
  good.send({{"id", 10}, {"method", "status.query"}});
  answer = good.read();
  ASSERT_TRUE(answer);
  EXPECT_TRUE((*answer)["result"].contains("state"));

  // The CLI's client: the token file by default, refused with a wrong one.
  ApiClient client;
  ASSERT_TRUE(connect_client(client, ApiEndpoint{{}, "127.0.0.1:" + port(), token_file}, error))
      << error;
  std::optional<json> info = client.call("info", json::object(), error);
  ASSERT_TRUE(info) << error;
  EXPECT_EQ((*info)["result"]["profile"], "bc-table-reference");
  ApiClient refused;
  EXPECT_FALSE(refused.connect_tcp(port(), off, error));
  EXPECT_NE(error.find("wrong token"), std::string::npos) << error;
  EXPECT_NE(log.str().find("gave a wrong token"), std::string::npos) << log.str();
}

TEST_F(ServeTcp, SilentClientClosedAtAuthDeadline) {
  DaemonOptions options;
  options.tcp = "0";
  options.tcp_auth_timeout_s = 0.2;
  start(options);
  const std::string token =
      client_token(default_token_file(scratch.path() / "state"), error).value_or("");
  ASSERT_FALSE(token.empty()) << error;

  Raw silent;
  ASSERT_TRUE(silent.connect(*daemon->tcp_endpoint()));
  Raw good;
  ASSERT_TRUE(good.connect(*daemon->tcp_endpoint()));
  good.send({{"id", 1}, {"method", "auth"}, {"params", {{"token", token}}}});
  ASSERT_TRUE(good.read());

  pollfd readable{silent.socket.native_handle(), POLLIN, 0};
  ASSERT_EQ(::poll(&readable, 1, 5000), 1) << "still open 5 s after a 0.2 s deadline";
  EXPECT_FALSE(silent.read()) << "the daemon closes a connection that never authenticates";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // past the deadline
  good.send({{"id", 2}, {"method", "info"}});
  const std::optional<json> answer = good.read();
  ASSERT_TRUE(answer) << "an authenticated client is not subject to the deadline";
  EXPECT_EQ((*answer)["result"]["profile"], "bc-table-reference");
  boost::asio::post(io, [this] { daemon->stop(); });
  loop.join();
  EXPECT_NE(log.str().find("sent no token within 0.2 s"), std::string::npos) << log.str();
}

TEST_F(ServeTcp, TokenFromTheEnvironmentAndAnExplicitAddress) {
  ::setenv(api_token_env, "env-token-1234", 1);
  DaemonOptions options;
  options.tcp = "127.0.0.1:0";
  start(options);
  ASSERT_TRUE(daemon->tcp_endpoint());
  EXPECT_NE(log.str().find("token from $TRUNNION_API_TOKEN"), std::string::npos) << log.str();
  ApiClient client;
  EXPECT_TRUE(client.connect_tcp("127.0.0.1:" + port(), "env-token-1234", error)) << error;
  ApiClient other;
  EXPECT_FALSE(other.connect_tcp("127.0.0.1:" + port(), "env-token-123", error));
  ::unsetenv(api_token_env);
}

TEST_F(ServeTcp, ABadAddressStopsTheDaemonFromStarting) {
  DaemonOptions options = testing::simulated_daemon_options(scratch.path());
  options.tcp = "localhost:7125";
  Daemon d(io, testing::shipped_profile("bc-table-reference"), options, log);
  EXPECT_FALSE(d.start());
  EXPECT_NE(log.str().find("'localhost' is not an IP address"), std::string::npos) << log.str();
}

}  // namespace
}  // namespace trunnion::host
