// The daemon's API methods as data (docs/api.md lists the same, in the same order): each
// method's name and params, which parse_api_request checks before any handler runs, and the
// table that binds each name to the daemon's handler for it.
#pragma once

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "host/api.hpp"

namespace trunnion::host {

struct ApiConnection;

struct ApiParam {
  const char* name;
  nlohmann::json::value_t type;  // number_float stands for any number
  bool required;
};

struct ApiMethod {
  const char* name;
  std::vector<ApiParam> params;
};

// Every method the daemon knows, in the order docs/api.md lists them.
const std::vector<ApiMethod>& api_method_list();
// The listed method of that name; nullptr when there is none.
const ApiMethod* find_api_method(std::string_view name);

class ApiMethodTable {
 public:
  using Reply = std::function<void(nlohmann::json)>;
  using Handler = std::function<void(const ApiRequest&, ApiConnection&, Reply)>;

  // Binds `name`, a method of api_method_list(), to `handler`. Throws std::logic_error for a
  // name not listed or bound twice: the table and the list must agree.
  ApiMethodTable& on(std::string_view name, Handler handler);
  // The listed methods that have no handler yet, in the list's order.
  std::vector<std::string> unbound() const;
  // Runs the request's handler; a method without one is answered method_not_found.
  void dispatch(const ApiRequest& request, ApiConnection& connection, Reply reply) const;

 private:
  std::map<std::string, Handler, std::less<>> handlers_;
};

}  // namespace trunnion::host
