// The daemon's JSON API (docs/api.md), pure: one request line in, a parsed request or the
// error to answer; the helpers the dispatcher needs that do not touch sockets (job paths
// kept inside the jobs directory, status diffs for subscribers). No I/O.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "machine_profiles/profile.hpp"

namespace trunnion::host {

// JSON-RPC-like error codes (the JSON-RPC 2.0 numbers where they fit).
enum class ApiError {
  parse_error = -32700,
  invalid_request = -32600,
  method_not_found = -32601,
  invalid_params = -32602,
  refused = -32000,  // the printer's state does not allow it now
  failed = -32001,   // tried, and it went wrong
};

struct ApiRequest {
  nlohmann::json id;  // echoed in the answer; null when absent
  std::string method;
  nlohmann::json params = nlohmann::json::object();
};

struct ApiParse {
  std::optional<ApiRequest> request;
  nlohmann::json error_response;  // set when request is empty
};

// The methods the daemon knows, in the order docs/api.md lists them.
const std::vector<std::string>& api_methods();

// One line (without its newline): a JSON object {"id"?, "method", "params"?}, the method
// known and its params of the right types. Never throws.
ApiParse parse_api_request(std::string_view line);

nlohmann::json api_result(const nlohmann::json& id, nlohmann::json result);
nlohmann::json api_error(const nlohmann::json& id, ApiError code, std::string message);
// A message the daemon pushes unasked (no id): {"method": ..., "params": ...}.
nlohmann::json api_notification(std::string method, nlohmann::json params);

// `requested` (relative to `jobs_dir`, or absolute) resolved inside `jobs_dir`; nullopt, with
// `error` set, when it escapes it (.., a symlink out, an absolute path elsewhere).
std::optional<std::filesystem::path> job_path_inside(const std::filesystem::path& jobs_dir,
                                                     const std::string& requested,
                                                     std::string& error);

// Whether reading the job at `job` (a file, or a directory and everything under it, through
// directory symlinks) would read anything outside `jobs_dir`: the reason when it would (no
// file is opened, so nothing of an outside file can reach a diagnostic), nullopt when not.
std::optional<std::string> job_leaves_jobs_dir(const std::filesystem::path& jobs_dir,
                                               const std::filesystem::path& job);

// What changed from `before` to `after` (both objects): keys whose values differ, recursing
// into objects; keys gone are null. Empty object when nothing changed.
nlohmann::json status_diff(const nlohmann::json& before, const nlohmann::json& after);

// The API token check: true when `given` equals `expected` (which must not be empty), in a time
// that depends only on the lengths, not on where they differ.
bool tokens_equal(std::string_view given, std::string_view expected);

// Where the TCP listener binds (machine_profiles reads it from a profile's api.tcp too).
using profile::parse_tcp_listen;
using profile::TcpListen;

}  // namespace trunnion::host
