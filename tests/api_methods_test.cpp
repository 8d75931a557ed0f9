// The API method table: the list parse_api_request checks against, the handlers the daemon
// binds to it, and docs/api.md, which must describe exactly the listed methods.
#include "host/api_methods.hpp"

#include <gtest/gtest.h>

#include <boost/asio/generic/stream_protocol.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/local/connect_pair.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "host/api_server.hpp"
#include "host/daemon.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;

// A connection on one end of a socket pair, as the API server makes them.
std::shared_ptr<ApiConnection> idle_connection(boost::asio::io_context& io) {
  boost::asio::local::stream_protocol::socket a(io), b(io);
  boost::asio::local::connect_pair(a, b);
  const boost::asio::generic::stream_protocol protocol(a.local_endpoint().protocol());
  boost::asio::generic::stream_protocol::socket s(io, protocol, a.release());
  return std::make_shared<ApiConnection>(std::move(s), false, 1, 1024);
}

TEST(ApiMethodTable, RunsTheHandlerBoundToTheMethod) {
  boost::asio::io_context io;
  const std::shared_ptr<ApiConnection> held = idle_connection(io);
  ApiConnection& connection = *held;
  ApiMethodTable table;
  std::string ran;
  table.on("info", [&](const ApiRequest& r, ApiConnection&, ApiMethodTable::Reply reply) {
    ran = "info";
    reply(api_result(r.id, {{"name", "trunnion"}}));
  });
  table.on("status.query", [&](const ApiRequest&, ApiConnection& c, ApiMethodTable::Reply) {
    ran = "status.query";
    c.subscribed = true;
  });
  json answer;
  table.dispatch(ApiRequest{7, "info", json::object()}, connection,
                 [&](json response) { answer = std::move(response); });
  EXPECT_EQ(ran, "info");
  EXPECT_EQ(answer["id"], 7);
  EXPECT_EQ(answer["result"]["name"], "trunnion");
  table.dispatch(ApiRequest{8, "status.query", json::object()}, connection, [](json) {});
  EXPECT_EQ(ran, "status.query");
  EXPECT_TRUE(connection.subscribed);
}

TEST(ApiMethodTable, AnswersAMethodWithoutAHandlerAsNotFound) {
  boost::asio::io_context io;
  const std::shared_ptr<ApiConnection> held = idle_connection(io);
  ApiConnection& connection = *held;
  ApiMethodTable table;
  table.on("info", [](const ApiRequest&, ApiConnection&, ApiMethodTable::Reply) {});
  json answer;
  table.dispatch(ApiRequest{"a", "jog", json::object()}, connection,
                 [&](json response) { answer = std::move(response); });
  EXPECT_EQ(answer["id"], "a");
  EXPECT_EQ(answer["error"]["code"], static_cast<int>(ApiError::method_not_found));
  EXPECT_EQ(answer["error"]["message"], "jog");
  const std::vector<std::string> unbound = table.unbound();
  EXPECT_EQ(unbound.size(), api_method_list().size() - 1);
  EXPECT_EQ(std::find(unbound.begin(), unbound.end(), "info"), unbound.end());
  EXPECT_NE(std::find(unbound.begin(), unbound.end(), "jog"), unbound.end());
}

TEST(ApiMethodTable, BindsOnlyListedMethodsAndEachOnce) {
  ApiMethodTable table;
  const auto nothing = [](const ApiRequest&, ApiConnection&, ApiMethodTable::Reply) {};
  EXPECT_THROW(table.on("print.explode", nothing), std::logic_error);
  table.on("home", nothing);
  EXPECT_THROW(table.on("home", nothing), std::logic_error);
}

TEST(ApiMethodTable, ListIsWhatTheParserChecks) {
  for (const ApiMethod& m : api_method_list()) {
    json request = {{"method", m.name}, {"params", json::object()}};
    json bad_type = request;
    for (const ApiParam& p : m.params) {
      if (p.required) {
        request["params"][p.name] = p.type == json::value_t::string    ? json("X")
                                    : p.type == json::value_t::boolean ? json(true)
                                                                       : json(1.5);
      }
      bad_type["params"][p.name] = json::array();
    }
    EXPECT_TRUE(parse_api_request(request.dump()).request) << request.dump();
    if (!m.params.empty()) {
      const ApiParse p = parse_api_request(bad_type.dump());
      ASSERT_FALSE(p.request) << bad_type.dump();
      EXPECT_EQ(p.error_response["error"]["code"], static_cast<int>(ApiError::invalid_params));
    }
  }
  EXPECT_EQ(find_api_method("print.explode"), nullptr);
  ASSERT_NE(find_api_method("jog"), nullptr);
  EXPECT_EQ(find_api_method("jog")->params.size(), 4u);
}

// docs/api.md's "Methods" table: its rows' methods and their rows' text.
std::vector<std::pair<std::string, std::string>> documented_methods() {
  std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/docs/api.md");
  std::vector<std::pair<std::string, std::string>> rows;
  std::string line;
  bool in_methods = false;
  while (std::getline(in, line)) {
    if (line.rfind("## ", 0) == 0) in_methods = line == "## Methods";
    if (!in_methods || line.rfind("| `", 0) != 0) continue;
    const std::size_t end = line.find("` |", 3);
    if (end == std::string::npos) continue;
    rows.emplace_back(line.substr(3, end - 3), line.substr(end + 3));
  }
  return rows;
}

TEST(ApiMethodTable, DocsDescribeExactlyTheListedMethodsInOrder) {
  const auto documented = documented_methods();
  std::vector<std::string> documented_names;
  for (const auto& [name, text] : documented) documented_names.push_back(name);
  std::vector<std::string> listed;
  for (const ApiMethod& m : api_method_list()) listed.emplace_back(m.name);
  EXPECT_EQ(documented_names, listed) << "docs/api.md, \"Methods\", against api_method_list()";
  for (const ApiMethod& m : api_method_list()) {
    const auto row = std::find_if(documented.begin(), documented.end(),
                                  [&](const auto& d) { return d.first == m.name; });
    if (row == documented.end()) continue;
    const std::string params = row->second.substr(0, row->second.find(" | "));
    for (const ApiParam& p : m.params) {
      EXPECT_NE(params.find("`" + std::string(p.name) + "`"), std::string::npos)
          << "docs/api.md: " << m.name << " does not name its param " << p.name;
    }
  }
}

TEST(ApiMethodTable, DaemonHandlesEveryListedMethod) {
  // The daemon binds its handlers when it is made and refuses to be made with one missing.
  testing::ScratchDirectory scratch;
  boost::asio::io_context io;
  std::ostringstream log;
  EXPECT_NO_THROW({
    Daemon daemon(io, testing::shipped_profile("bc-table-reference"),
                  testing::simulated_daemon_options(scratch.path()), log);
  });
}

}  // namespace
}  // namespace trunnion::host
