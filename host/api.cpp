#include "host/api.hpp"

#include <algorithm>

#include "host/api_methods.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;

bool has_type(const json& value, json::value_t type) {
  if (type == json::value_t::number_float) return value.is_number();
  return value.type() == type;
}

const char* type_name(json::value_t type) {
  switch (type) {
    case json::value_t::string:
      return "a string";
    case json::value_t::boolean:
      return "true or false";
    default:
      return "a number";
  }
}

}  // namespace

const std::vector<std::string>& api_methods() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const ApiMethod& m : api_method_list()) out.emplace_back(m.name);
    return out;
  }();
  return names;
}

json api_result(const json& id, json result) {
  return json{{"id", id}, {"result", std::move(result)}};
}

json api_error(const json& id, ApiError code, std::string message) {
  return json{{"id", id},
              {"error", {{"code", static_cast<int>(code)}, {"message", std::move(message)}}}};
}

json api_notification(std::string method, json params) {
  return json{{"method", std::move(method)}, {"params", std::move(params)}};
}

ApiParse parse_api_request(std::string_view line) {
  ApiParse out;
  json message = json::parse(line.begin(), line.end(), nullptr, /*allow_exceptions=*/false);
  if (message.is_discarded()) {
    out.error_response =
        api_error(nullptr, ApiError::parse_error, "not JSON: expected one JSON object per line");
    return out;
  }
  if (!message.is_object()) {
    out.error_response =
        api_error(nullptr, ApiError::invalid_request, "expected a JSON object with \"method\"");
    return out;
  }
  ApiRequest request;
  if (const auto id = message.find("id"); id != message.end()) {
    if (!id->is_number() && !id->is_string() && !id->is_null()) {
      out.error_response =
          api_error(nullptr, ApiError::invalid_request, "\"id\" must be a number or a string");
      return out;
    }
    request.id = *id;
  }
  const auto method = message.find("method");
  if (method == message.end() || !method->is_string()) {
    out.error_response =
        api_error(request.id, ApiError::invalid_request, "\"method\" must be a string");
    return out;
  }
  request.method = method->get<std::string>();
  const ApiMethod* known = find_api_method(request.method);
  if (!known) {
    out.error_response = api_error(request.id, ApiError::method_not_found,
                                   "unknown method \"" + request.method + "\" (see `info`)");
    return out;
  }
  if (const auto params = message.find("params"); params != message.end()) {
    if (!params->is_object()) {
      out.error_response =
          api_error(request.id, ApiError::invalid_params, "\"params\" must be an object");
      return out;
    }
    request.params = *params;
  }
  for (const auto& [key, value] : request.params.items()) {
    const std::string& name = key;  // a structured binding cannot be captured (clang 14)
    const auto param = std::find_if(known->params.begin(), known->params.end(),
                                    [&](const ApiParam& p) { return name == p.name; });
    if (param == known->params.end()) {
      out.error_response = api_error(request.id, ApiError::invalid_params,
                                     request.method + ": unknown parameter \"" + key + "\"");
      return out;
    }
    if (!has_type(value, param->type)) {
      out.error_response =
          api_error(request.id, ApiError::invalid_params,
                    request.method + ": \"" + key + "\" must be " + type_name(param->type));
      return out;
    }
  }
  for (const ApiParam& p : known->params) {
    if (p.required && !request.params.contains(p.name)) {
      out.error_response = api_error(request.id, ApiError::invalid_params,
                                     request.method + ": \"" + p.name + "\" is required");
      return out;
    }
  }
  out.request = std::move(request);
  return out;
}

std::optional<std::filesystem::path> job_path_inside(const std::filesystem::path& jobs_dir,
                                                     const std::string& requested,
                                                     std::string& error) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path root = fs::weakly_canonical(jobs_dir, ec);
  if (ec) {
    error = "the jobs directory " + jobs_dir.string() + " cannot be resolved: " + ec.message();
    return std::nullopt;
  }
  if (requested.empty() || requested.find('\0') != std::string::npos) {
    error = "expected a job path inside " + root.string();
    return std::nullopt;
  }
  const fs::path candidate =
      fs::path(requested).is_absolute() ? fs::path(requested) : root / fs::path(requested);
  const fs::path resolved = fs::weakly_canonical(candidate, ec);
  if (ec) {
    error = requested + ": cannot be resolved: " + ec.message();
    return std::nullopt;
  }
  const fs::path relative = resolved.lexically_relative(root);
  if (relative.empty() || relative == "." || *relative.begin() == ".." || relative.is_absolute()) {
    error = requested + ": outside the jobs directory " + root.string() + "; refused";
    return std::nullopt;
  }
  return resolved;
}

std::optional<std::string> job_leaves_jobs_dir(const std::filesystem::path& jobs_dir,
                                               const std::filesystem::path& job) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path root = fs::weakly_canonical(jobs_dir, ec);
  if (ec) return "the jobs directory " + jobs_dir.string() + " cannot be resolved: " + ec.message();
  const auto inside = [&root](const fs::path& p) {
    std::error_code resolve_error;
    const fs::path resolved = fs::weakly_canonical(p, resolve_error);
    if (resolve_error) return false;
    const fs::path relative = resolved.lexically_relative(root);
    return !relative.empty() && relative != "." && *relative.begin() != "..";
  };
  const auto name = [&root](const fs::path& p) {
    const fs::path relative = p.lexically_relative(root);
    return relative.empty() ? p.string() : relative.string();
  };
  const fs::path start = fs::absolute(job, ec);
  if (ec || !inside(start)) {
    return name(job) + ": leads outside the jobs directory; refused, not read";
  }
  if (!fs::is_directory(start, ec)) return std::nullopt;
  // Through directory symlinks, as the job's reader would; a link loop stops at the depth.
  constexpr int kDeepest = 16;
  auto it =
      fs::recursive_directory_iterator(start, fs::directory_options::follow_directory_symlink, ec);
  for (; !ec && it != fs::end(it); it.increment(ec)) {
    if (it.depth() >= kDeepest) it.disable_recursion_pending();
    std::error_code link_error;
    if (it->is_symlink(link_error) && !inside(it->path())) {
      return name(job) + ": " + name(it->path()) +
             " leads outside the jobs directory; refused, not read";
    }
  }
  if (ec) return name(job) + ": cannot be listed: " + ec.message();
  return std::nullopt;
}

bool tokens_equal(std::string_view given, std::string_view expected) {
  // Every byte of the longer string is looked at whatever the others are, so the time taken
  // says nothing of where the first difference is.
  const std::size_t n = std::max(given.size(), expected.size());
  unsigned difference = given.size() == expected.size() ? 0u : 1u;
  for (std::size_t i = 0; i < n; ++i) {
    const auto a = static_cast<unsigned char>(i < given.size() ? given[i] : 0);
    const auto b = static_cast<unsigned char>(i < expected.size() ? expected[i] : 0);
    difference |= static_cast<unsigned>(a ^ b);
  }
  // volatile: keep the compiler from turning the loop into an early-exit comparison.
  volatile unsigned result = difference;
  return result == 0 && !expected.empty();
}

json status_diff(const json& before, const json& after) {
  json diff = json::object();
  if (!after.is_object()) return diff;
  for (const auto& [key, value] : after.items()) {
    const auto old = before.is_object() ? before.find(key) : before.end();
    if (before.is_object() && old != before.end()) {
      if (*old == value) continue;
      if (old->is_object() && value.is_object()) {
        diff[key] = status_diff(*old, value);
        continue;
      }
    }
    diff[key] = value;
  }
  if (before.is_object()) {
    for (const auto& [key, value] : before.items()) {
      if (!after.contains(key)) diff[key] = nullptr;
    }
  }
  return diff;
}

}  // namespace trunnion::host
