// A small typed reader over yaml-cpp nodes that checks every key, type and range, and collects
// every error with its line and column instead of stopping at the first. Shared by the loaders
// of the machine profile and the job manifest.
#pragma once

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "io/diagnostic.hpp"

namespace trunnion::checked_yaml {

using Eigen::Vector3d;

struct Range {
  double min;
  double max;
  bool min_exclusive = false;
};

inline std::string describe(const Range& r) {
  if (std::isinf(r.max)) return fmt::format("a number {} {}", r.min_exclusive ? ">" : ">=", r.min);
  return fmt::format("a number from {} to {}{}", r.min, r.max,
                     r.min_exclusive ? " (exclusive of the low end)" : "");
}

class Reporter {
 public:
  // `document` names the whole file in messages about its top level, e.g. "the profile".
  explicit Reporter(std::string_view file, std::string_view document = "the document")
      : file_(file), document_(document) {}

  void error(const YAML::Mark& mark, std::string message) {
    errors_.push_back(Diagnostic{file_, mark.line >= 0 ? mark.line + 1 : 0,
                                 mark.column >= 0 ? mark.column + 1 : 0, std::move(message)});
  }
  std::vector<Diagnostic>& errors() { return errors_; }
  const std::string& document() const { return document_; }

 private:
  std::string file_;
  std::string document_;
  std::vector<Diagnostic> errors_;
};

// One YAML mapping being read. Every key a reader asks for is marked as known; keys nobody
// asked for are reported by finish() as unknown, with the list of keys that were expected.
class Section {
 public:
  // `mark` locates the section itself (its key), for errors about keys it lacks. A section
  // that is absent altogether reports none of its own required keys: its parent already
  // said it is missing, or it is optional and its defaults apply.
  Section(Reporter& reporter, const std::optional<YAML::Node>& node, std::string path,
          YAML::Mark mark)
      : reporter_(reporter), path_(std::move(path)), mark_(mark), absent_(!node) {
    if (!node || node->IsNull()) return;
    read_entries(*node);
  }

  const YAML::Mark& mark() const { return mark_; }
  const std::string& path() const { return path_; }
  Reporter& reporter() { return reporter_; }

 private:
  void read_entries(const YAML::Node& node) {
    if (!node.IsMap()) {
      reporter_.error(valid(node.Mark()) ? node.Mark() : mark_,
                      fmt::format("'{}' must be a mapping of keys to values", display_path()));
      return;
    }
    for (auto it = node.begin(); it != node.end(); ++it) {
      std::string key = it->first.IsScalar() ? it->first.Scalar() : std::string();
      for (const Entry& seen : entries_) {
        if (seen.key == key) {
          reporter_.error(it->first.Mark(), fmt::format("duplicate key '{}'{}", key, where()));
        }
      }
      entries_.push_back(Entry{std::move(key), it->first, it->second, false});
    }
  }

 public:
  // The value node of `key`, or nullopt; a missing required key is reported.
  std::optional<YAML::Node> take(std::string_view key, bool required) {
    expected_.emplace_back(key);
    for (Entry& entry : entries_) {
      if (entry.key == key && !entry.taken) {
        entry.taken = true;
        return entry.value;
      }
    }
    if (required && !absent_) {
      reporter_.error(mark_, fmt::format("missing key '{}'{}", key, where()));
    }
    return std::nullopt;
  }

  // Marks `key` as known but not allowed here, with the reason.
  void forbid(std::string_view key, std::string_view reason) {
    if (auto node = take(key, false)) {
      reporter_.error(key_mark(key), fmt::format("key '{}'{} {}", key, where(), reason));
    }
  }

  bool has(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key) return true;
    return false;
  }

  double number(std::string_view key, double fallback, const Range& range, double scale = 1.0) {
    auto node = take(key, false);
    if (!node) return fallback;
    return parse_number(*node, key, range, fallback / scale) * scale;
  }

  std::optional<double> required_number(std::string_view key, const Range& range,
                                        double scale = 1.0) {
    auto node = take(key, true);
    if (!node) return std::nullopt;
    const double value = parse_number(*node, key, range, std::nan(""));
    if (std::isnan(value)) return std::nullopt;
    return value * scale;
  }

  bool boolean(std::string_view key, bool fallback) {
    auto node = take(key, false);
    if (!node) return fallback;
    bool value = fallback;
    if (!node->IsScalar() || !YAML::convert<bool>::decode(*node, value)) {
      value_error(*node, key, "true or false");
      return fallback;
    }
    return value;
  }

  std::string text(std::string_view key, std::string fallback, bool required = false) {
    auto node = take(key, required);
    if (!node) return fallback;
    if (!node->IsScalar() || node->Scalar().empty()) {
      value_error(*node, key, "a non-empty string");
      return fallback;
    }
    return node->Scalar();
  }

  template <typename T>
  std::optional<T> choice(std::string_view key,
                          std::initializer_list<std::pair<std::string_view, T>> options,
                          bool required) {
    auto node = take(key, required);
    if (!node) return std::nullopt;
    if (node->IsScalar()) {
      for (const auto& [name, value] : options)
        if (node->Scalar() == name) return value;
    }
    std::string names;
    for (const auto& option : options)
      names += (names.empty() ? "" : ", ") + std::string(option.first);
    value_error(*node, key, "one of: " + names);
    return std::nullopt;
  }

  Vector3d vector3(std::string_view key, const Vector3d& fallback) {
    auto node = take(key, false);
    if (!node) return fallback;
    if (!node->IsSequence() || node->size() != 3) {
      value_error(*node, key, "a list of three numbers [x, y, z] in mm");
      return fallback;
    }
    Vector3d v = fallback;
    for (std::size_t i = 0; i < 3; ++i) {
      const YAML::Node element = (*node)[i];
      double value = 0.0;
      if (!element.IsScalar() || !YAML::convert<double>::decode(element, value) ||
          !std::isfinite(value)) {
        reporter_.error(element.Mark(),
                        fmt::format("'{}' element {} is {}, expected a finite number in mm",
                                    child_path(key), i + 1, shown(element)));
        return fallback;
      }
      v[static_cast<Eigen::Index>(i)] = value;
    }
    return v;
  }

  // A nested mapping; when it is absent the child reads nothing and every getter falls
  // back to its default (or reports its required keys as missing).
  Section child(std::string_view key, bool required) {
    auto node = take(key, required);
    return Section(reporter_, node, child_path(key), node ? key_mark(key) : mark_);
  }

  YAML::Mark key_mark(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key) return entry.key_node.Mark();
    return mark_;
  }

  YAML::Mark value_mark(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key && valid(entry.value.Mark())) return entry.value.Mark();
    return key_mark(key);
  }

  void finish() {
    for (const Entry& entry : entries_) {
      if (entry.taken) continue;
      bool known = false;
      for (const std::string& e : expected_) known = known || e == entry.key;
      if (known) continue;  // a duplicate, already reported
      std::string names;
      for (std::size_t i = 0; i < expected_.size(); ++i) {
        // Each key once (forbid() and take() may both have named it), by exact match: a
        // substring test would drop 'radius' after 'nozzle_radius'.
        if (std::find(expected_.begin(), expected_.begin() + static_cast<std::ptrdiff_t>(i),
                      expected_[i]) != expected_.begin() + static_cast<std::ptrdiff_t>(i)) {
          continue;
        }
        names += (names.empty() ? "" : ", ") + expected_[i];
      }
      reporter_.error(entry.key_node.Mark(), fmt::format("unknown key '{}'{}, expected one of: {}",
                                                         entry.key, where(), names));
    }
  }

  std::string child_path(std::string_view key) const {
    return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  }

  void value_error(const YAML::Node& node, std::string_view key, std::string_view expected) {
    reporter_.error(valid(node.Mark()) ? node.Mark() : key_mark(key),
                    fmt::format("'{}' is {}, expected {}", child_path(key), shown(node), expected));
  }

 private:
  struct Entry {
    std::string key;
    YAML::Node key_node;
    YAML::Node value;
    bool taken;
  };

  static bool valid(const YAML::Mark& m) { return m.line >= 0; }

  static std::string shown(const YAML::Node& node) {
    if (node.IsNull()) return "empty";
    if (node.IsScalar()) return "'" + node.Scalar() + "'";
    if (node.IsSequence()) return "a list";
    if (node.IsMap()) return "a mapping";
    return "invalid";
  }

  std::string where() const { return path_.empty() ? "" : " in '" + path_ + "'"; }
  std::string display_path() const { return path_.empty() ? reporter_.document() : path_; }

  double parse_number(const YAML::Node& node, std::string_view key, const Range& range,
                      double fallback) {
    double value = 0.0;
    if (!node.IsScalar() || !YAML::convert<double>::decode(node, value) || !std::isfinite(value)) {
      value_error(node, key, describe(range));
      return fallback;
    }
    const bool below = range.min_exclusive ? value <= range.min : value < range.min;
    if (below || value > range.max) {
      value_error(node, key, describe(range));
      return fallback;
    }
    return value;
  }

  Reporter& reporter_;
  std::string path_;
  YAML::Mark mark_;
  bool absent_;
  std::vector<Entry> entries_;
  std::vector<std::string> expected_;
};

}  // namespace trunnion::checked_yaml
