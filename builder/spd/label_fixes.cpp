#include "builder/spd/label_fixes.h"

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/spd/validate.h"
#include "builder/util/sha256.h"

namespace covlm::spd {
namespace {

using json = nlohmann::json;

constexpr std::pair<const char*, FixSide> kSides[] = {
    {"vehicle-side", FixSide::Vehicle}, {"infrastructure-side", FixSide::Infra}, {"cooperative", FixSide::Coop}};

std::string key_of(FixSide side, const std::string& frame) {
  return std::to_string(static_cast<int>(side)) + "/" + frame;
}

}  // namespace

const std::vector<size_t>* LabelFixes::of(FixSide side, const std::string& frame) const {
  auto it = by_frame.find(key_of(side, frame));
  return it == by_frame.end() ? nullptr : &it->second;
}

LabelFixes load_label_fixes(const std::filesystem::path& file, std::vector<Problem>& problems) {
  LabelFixes out;
  out.file = file.string();
  const auto problem = [&](std::string field, std::string message) {
    problems.push_back({out.file, std::move(field), std::move(message)});
  };
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    problem("", "cannot open the label fixes file");
    return out;
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  out.sha256 = sha256_hex(text);
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    problem("", std::string("malformed JSON: ") + e.what());
    return out;
  }
  if (!j.is_object()) {
    problem("", "expected an object {\"vehicle-side\": [...], \"infrastructure-side\": [...], \"cooperative\": [...]}");
    return out;
  }
  for (const auto& [name, side] : kSides) {
    auto it = j.find(name);
    if (it == j.end()) continue;  // a file may fix one side only
    if (!it->is_array()) {
      problem(name, "expected an array of {frame, token, operation}");
      continue;
    }
    for (size_t i = 0; i < it->size(); ++i) {
      const json& e = (*it)[i];
      const std::string at = std::string(name) + "[" + std::to_string(i) + "]";
      if (!e.is_object() || !e.contains("frame") || !e["frame"].is_string() || !e.contains("token") ||
          !e["token"].is_string() || !e.contains("operation") || !e["operation"].is_array()) {
        problem(at, "expected {\"frame\": string, \"token\": string, \"operation\": [] or [TYPE, TRACK_ID]}");
        continue;
      }
      LabelFix f;
      f.side = side;
      f.frame = e["frame"].get<std::string>();
      f.token = e["token"].get<std::string>();
      if (std::string why = frame_id_problem(f.frame); !why.empty()) {
        problem(at + ".frame", why);
        continue;
      }
      const json& op = e["operation"];
      if (!op.empty()) {
        const bool shape = op.size() == 2 && op[0].is_string() && op[1].is_string();
        const auto type = shape ? parse_class(op[0].get<std::string>()) : std::nullopt;
        if (!type) {
          problem(at + ".operation", "expected [] (delete) or [TYPE, TRACK_ID] with one of the 10 SPD classes");
          continue;
        }
        f.new_type = type;
        f.new_track_id = op[1].get<std::string>();
        if (std::string why = track_id_problem(f.new_track_id, false); !why.empty()) {
          problem(at + ".operation[1]", why);
          continue;
        }
      }
      out.by_frame[key_of(side, f.frame)].push_back(out.fixes.size());
      out.fixes.push_back(std::move(f));
    }
  }
  return out;
}

std::string label_fixes_json(const std::vector<LabelFix>& fixes) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (const auto& [name, side] : kSides) {
    nlohmann::ordered_json a = nlohmann::ordered_json::array();
    for (const auto& f : fixes) {
      if (f.side != side) continue;
      nlohmann::ordered_json op = nlohmann::ordered_json::array();
      if (f.new_type) op = {std::string(class_name(*f.new_type)), f.new_track_id};
      a.push_back({{"frame", f.frame}, {"token", f.token}, {"operation", op}});
    }
    j[name] = std::move(a);
  }
  return j.dump(4);
}

}  // namespace covlm::spd
