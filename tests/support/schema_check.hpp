#pragma once
/// A JSON Schema checker for the subset our schemas use (type, const, enum, properties,
/// required, additionalProperties:false, items, minItems/maxItems, minimum/maximum,
/// exclusiveMinimum, anyOf). Returns "" when valid, else the first violation with its path.
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

namespace rinknav::test {

inline bool type_matches(const nlohmann::json& v, const std::string& t) {
  if (t == "object") return v.is_object();
  if (t == "array") return v.is_array();
  if (t == "string") return v.is_string();
  if (t == "integer")
    return v.is_number_integer() ||
           (v.is_number_float() && v.get<double>() == static_cast<double>(static_cast<long long>(v.get<double>())));
  if (t == "number") return v.is_number();
  if (t == "boolean") return v.is_boolean();
  if (t == "null") return v.is_null();
  return false;
}

inline std::string schema_violation(const nlohmann::json& schema, const nlohmann::json& v,
                                    const std::string& path = "$") {
  if (auto t = schema.find("type"); t != schema.end()) {
    bool ok = false;
    if (t->is_string())
      ok = type_matches(v, *t);
    else
      for (const auto& x : *t) ok = ok || type_matches(v, x);
    if (!ok) return path + ": wrong type " + std::string(v.type_name());
  }
  if (auto c = schema.find("const"); c != schema.end() && *c != v) return path + ": expected " + c->dump();
  if (auto e = schema.find("enum"); e != schema.end()) {
    bool found = false;
    for (const auto& x : *e) found = found || x == v;
    if (!found) return path + ": " + v.dump() + " not in enum";
  }
  if (auto a = schema.find("anyOf"); a != schema.end()) {
    bool any = false;
    for (const auto& s : *a) any = any || schema_violation(s, v, path).empty();
    if (!any) return path + ": matches none of anyOf";
  }
  if (v.is_number()) {
    const double d = v.get<double>();
    if (auto m = schema.find("minimum"); m != schema.end() && d < m->get<double>()) return path + ": below minimum";
    if (auto m = schema.find("maximum"); m != schema.end() && d > m->get<double>()) return path + ": above maximum";
    if (auto m = schema.find("exclusiveMinimum"); m != schema.end() && d <= m->get<double>())
      return path + ": not above exclusiveMinimum";
  }
  if (v.is_object()) {
    if (auto r = schema.find("required"); r != schema.end())
      for (const auto& k : *r)
        if (!v.contains(k.get<std::string>())) return path + ": missing " + k.get<std::string>();
    const auto props = schema.value("properties", nlohmann::json::object());
    for (auto it = v.begin(); it != v.end(); ++it) {
      if (props.contains(it.key())) {
        auto err = schema_violation(props[it.key()], it.value(), path + "." + it.key());
        if (!err.empty()) return err;
      } else if (schema.value("additionalProperties", true) == false) {
        return path + ": unexpected key " + it.key();
      }
    }
  }
  if (v.is_array()) {
    if (auto m = schema.find("minItems"); m != schema.end() && v.size() < m->get<std::size_t>())
      return path + ": too few items";
    if (auto m = schema.find("maxItems"); m != schema.end() && v.size() > m->get<std::size_t>())
      return path + ": too many items";
    if (auto items = schema.find("items"); items != schema.end())
      for (std::size_t i = 0; i < v.size(); ++i) {
        auto err = schema_violation(*items, v[i], path + "[" + std::to_string(i) + "]");
        if (!err.empty()) return err;
      }
  }
  return "";
}

inline nlohmann::json load_json_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return nlohmann::json::parse(ss.str());
}

inline std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace rinknav::test
