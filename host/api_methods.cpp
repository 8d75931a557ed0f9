#include "host/api_methods.hpp"

#include <algorithm>
#include <stdexcept>

namespace trunnion::host {

using nlohmann::json;

const std::vector<ApiMethod>& api_method_list() {
  static const std::vector<ApiMethod> table = {
      {"info", {}},
      {"status.query", {}},
      {"status.subscribe", {}},
      {"status.unsubscribe", {}},
      {"gcode.script", {{"script", json::value_t::string, true}}},
      {"print.start", {{"job", json::value_t::string, true}}},
      {"print.pause", {{"reason", json::value_t::string, false}}},
      {"print.resume", {}},
      {"print.cancel", {}},
      {"jog",
       {{"axis", json::value_t::string, true},
        {"distance", json::value_t::number_float, true},
        {"speed", json::value_t::number_float, false},
        {"frame", json::value_t::string, false}}},
      {"home", {{"axes", json::value_t::string, false}}},
      {"temperature.set",
       {{"heater", json::value_t::string, true},
        {"target", json::value_t::number_float, true},
        {"wait", json::value_t::boolean, false}}},
      {"emergency_stop", {{"reason", json::value_t::string, false}}},
      {"reset", {}},
      {"connect", {}},
      {"gpio.trip",
       {{"input", json::value_t::string, true}, {"active", json::value_t::boolean, false}}},
      {"job.list", {}},
      {"job.validate", {{"job", json::value_t::string, true}}},
      {"auth", {{"token", json::value_t::string, true}}},
  };
  return table;
}

const ApiMethod* find_api_method(std::string_view name) {
  const auto& list = api_method_list();
  const auto found =
      std::find_if(list.begin(), list.end(), [&](const ApiMethod& m) { return name == m.name; });
  return found == list.end() ? nullptr : &*found;
}

ApiMethodTable& ApiMethodTable::on(std::string_view name, Handler handler) {
  if (!find_api_method(name)) {
    throw std::logic_error("ApiMethodTable: \"" + std::string(name) +
                           "\" is not a method of api_method_list()");
  }
  if (!handlers_.emplace(std::string(name), std::move(handler)).second) {
    throw std::logic_error("ApiMethodTable: \"" + std::string(name) + "\" is bound twice");
  }
  return *this;
}

std::vector<std::string> ApiMethodTable::unbound() const {
  std::vector<std::string> out;
  for (const ApiMethod& m : api_method_list()) {
    if (!handlers_.contains(std::string_view(m.name))) out.emplace_back(m.name);
  }
  return out;
}

void ApiMethodTable::dispatch(const ApiRequest& request, ApiConnection& connection,
                              Reply reply) const {
  const auto handler = handlers_.find(request.method);
  if (handler == handlers_.end()) {
    reply(api_error(request.id, ApiError::method_not_found, request.method));
    return;
  }
  handler->second(request, connection, std::move(reply));
}

}  // namespace trunnion::host
