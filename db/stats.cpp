#include "db/stats.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <map>
#include <set>

#include "builder/checks/checks.h"
#include "db/drafts_db.h"

namespace covlm::db {
namespace {

using ojson = nlohmann::ordered_json;

// Rows of (key, count) from a two-column query.
ojson counts(Connection& c, const std::string& sql) {
  ojson out = ojson::object();
  Statement s(c, sql);
  while (s.step()) out[s.text(0)] = s.int64(1);
  return out;
}

int64_t scalar(Connection& c, const std::string& sql) {
  Statement s(c, sql);
  return s.step() ? s.int64(0) : 0;
}

double median(std::vector<int64_t> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? static_cast<double>(v[n / 2]) : 0.5 * static_cast<double>(v[n / 2 - 1] + v[n / 2]);
}

double share(int64_t a, int64_t b) { return b ? static_cast<double>(a) / static_cast<double>(b) : 0.0; }

// The drafts of each layer and, over the current versions, how many pass each check: the
// consistency rows of the paper's annotation-validation table.
ojson draft_stats(Connection& c) {
  ojson layers = ojson::object();
  {
    Statement s(c, "SELECT i.layer, COUNT(*), COUNT(v.item_id) FROM items i LEFT JOIN "
                   "(SELECT DISTINCT item_id FROM item_versions) v ON v.item_id = i.item_id GROUP BY i.layer ORDER BY i.layer");
    while (s.step()) layers[s.text(0)] = {{"items", s.int64(1)}, {"drafted", s.int64(2)}, {"undrafted", s.int64(1) - s.int64(2)}};
  }
  constexpr const char* kCurrent =
      "SELECT v.version_id, v.draft_status, v.attempts, v.drafter, i.layer FROM item_versions v JOIN items i "
      "ON i.item_id = v.item_id WHERE v.version_no = (SELECT MAX(version_no) FROM item_versions w WHERE w.item_id = v.item_id)";
  {
    Statement s(c, std::string("SELECT layer, draft_status, COUNT(*) FROM (") + kCurrent + ") GROUP BY layer, draft_status ORDER BY 1, 2");
    while (s.step()) layers[s.text(0)]["current_" + s.text(1)] = s.int64(2);
  }
  {
    Statement s(c, std::string("SELECT layer, SUM(attempts = 1), SUM(attempts > 1) FROM (") + kCurrent + ") GROUP BY layer ORDER BY 1");
    while (s.step()) {
      layers[s.text(0)]["first_attempt"] = s.int64(1);
      layers[s.text(0)]["asked_again"] = s.int64(2);
    }
  }
  {
    Statement s(c, std::string("SELECT layer, drafter, COUNT(*) FROM (") + kCurrent + ") GROUP BY layer, drafter ORDER BY 1, 2");
    while (s.step()) layers[s.text(0)]["by_drafter"][s.text(1)] = s.int64(2);
  }
  ojson checks = ojson::object();
  {
    Statement s(c, std::string("SELECT cur.layer, r.check_name, SUM(r.passed), COUNT(*) FROM check_results r JOIN (") + kCurrent +
                       ") cur ON cur.version_id = r.version_id GROUP BY cur.layer, r.check_name ORDER BY 1, 2");
    while (s.step()) checks[s.text(1)][s.text(0)] = {{"passed", s.int64(2)}, {"checked", s.int64(3)}};
  }
  return {{"layers", layers},
          {"checks", checks},
          {"cached_responses", scalar(c, "SELECT COUNT(*) FROM request_cache")}};
}

}  // namespace

ojson rule_layer_stats(WorkDb& db) {
  Connection& c = db.conn();
  ojson st = ojson::object();
  st["frames"] = {{"total", scalar(c, "SELECT COUNT(*) FROM frames")},
                  {"by_split", counts(c, "SELECT split, COUNT(*) FROM frames GROUP BY split ORDER BY split")},
                  {"roadside_missing", scalar(c, "SELECT COUNT(*) FROM frames WHERE roadside_present = 0")},
                  {"sequences", scalar(c, "SELECT COUNT(DISTINCT sequence_id) FROM frames")}};
  st["cp_examples"] = {
      {"total", scalar(c, "SELECT COUNT(*) FROM frames WHERE complete_horizon = 1")},
      {"by_split", counts(c, "SELECT split, COUNT(*) FROM frames WHERE complete_horizon = 1 GROUP BY split ORDER BY split")}};

  const int64_t objects = scalar(c, "SELECT COUNT(*) FROM objects");
  const int64_t infra_only = scalar(c, "SELECT COUNT(*) FROM objects WHERE source = 'infra_only'");
  ojson by_class = ojson::object();
  {
    Statement s(c, "SELECT category, source, COUNT(*) FROM objects GROUP BY category, source ORDER BY category, source");
    while (s.step()) by_class[s.text(0)][s.text(1)] = s.int64(2);
  }
  st["objects"] = {{"total", objects},
                   {"by_source", counts(c, "SELECT source, COUNT(*) FROM objects GROUP BY source ORDER BY source")},
                   {"infra_only_share", share(infra_only, objects)},
                   {"by_class_and_source", by_class},
                   {"by_motion_state", counts(c, "SELECT motion_state, COUNT(*) FROM objects GROUP BY motion_state ORDER BY motion_state")}};
  // The L1 source view against the label's own from_side, where the labels carry it: veh agrees
  // with ego_only, inf with infra_only, coop with both (docs/rule-layers.md).
  {
    ojson pairs = ojson::object();
    int64_t compared = 0, agree = 0;
    Statement s(c, "SELECT from_side, source, COUNT(*) FROM objects WHERE from_side != '' "
                   "GROUP BY from_side, source ORDER BY from_side, source");
    while (s.step()) {
      const std::string side = s.text(0), source = s.text(1);
      const int64_t n = s.int64(2);
      pairs[side + " / " + source] = n;
      compared += n;
      if ((side == "veh" && source == "ego_only") || (side == "inf" && source == "infra_only") ||
          (side == "coop" && source == "both"))
        agree += n;
    }
    if (compared > 0)
      st["objects"]["from_side_agreement"] = {
          {"compared", compared}, {"agree", agree}, {"share", share(agree, compared)}, {"by_pair", std::move(pairs)}};
  }

  ojson track_notes = ojson::object();
  for (const auto& m : db.sequence_motion())
    if (m.rule == MotionRule::Track) track_notes[m.note] = track_notes.value(m.note, 0) + 1;
  st["motion_rule"] = {{"by_rule", counts(c, "SELECT motion_rule, COUNT(*) FROM sequence_motion GROUP BY motion_rule ORDER BY motion_rule")},
                       {"track_rule_notes", track_notes}};

  std::vector<int64_t> per_frame;
  {
    Statement s(c, "SELECT f.sample_id, COUNT(o.sample_id) FROM frames f LEFT JOIN objects o "
                   "ON o.sample_id = f.sample_id AND o.source = 'infra_only' GROUP BY f.sample_id ORDER BY f.sample_id");
    while (s.step()) per_frame.push_back(s.int64(1));
  }
  const int64_t with_infra = std::count_if(per_frame.begin(), per_frame.end(), [](int64_t n) { return n > 0; });
  ojson hist = ojson::object();
  for (int64_t n : per_frame) {
    const std::string k = std::to_string(n);
    hist[k] = hist.value(k, 0) + 1;
  }
  st["roadside_only_per_frame"] = {{"frames_with_any", with_infra},
                                   {"frames_with_any_share", share(with_infra, static_cast<int64_t>(per_frame.size()))},
                                   {"median", median(per_frame)},
                                   {"histogram", hist}};

  ojson tasks = ojson::object();
  {
    Statement s(c, "SELECT i.template_id, f.split, SUM(i.eligible), COUNT(*) FROM cdqa_items i JOIN frames f "
                   "ON f.sample_id = i.sample_id WHERE i.use IN ('scored', 'diagnostic') "
                   "GROUP BY i.template_id, f.split ORDER BY i.template_id, f.split");
    while (s.step()) tasks[s.text(0)][s.text(1)] = {{"eligible", s.int64(2)}, {"items", s.int64(3)}};
  }
  ojson reasons = ojson::object();
  {
    Statement s(c, "SELECT template_id, exclusion_reason, COUNT(*) FROM cdqa_items WHERE eligible = 0 "
                   "AND use IN ('scored', 'diagnostic') GROUP BY template_id, exclusion_reason ORDER BY template_id, exclusion_reason");
    while (s.step()) reasons[s.text(0)][s.text(1)] = s.int64(2);
  }
  st["cdqa"] = {{"items", scalar(c, "SELECT COUNT(*) FROM cdqa_items")},
                {"eligible_by_task_and_split", tasks},
                {"exclusions", reasons}};

  ojson commands = ojson::object(), maneuvers = ojson::object();
  {
    Statement s(c, "SELECT f.split, p.command, COUNT(*) FROM plans p JOIN frames f ON f.sample_id = p.sample_id "
                   "WHERE p.complete = 1 GROUP BY f.split, p.command ORDER BY f.split, p.command");
    while (s.step()) commands[s.text(0)][s.text(1)] = s.int64(2);
  }
  {
    Statement s(c, "SELECT f.split, p.maneuver, COUNT(*) FROM plans p JOIN frames f ON f.sample_id = p.sample_id "
                   "WHERE p.complete = 1 GROUP BY f.split, p.maneuver ORDER BY f.split, p.maneuver");
    while (s.step()) maneuvers[s.text(0)][s.text(1)] = s.int64(2);
  }
  st["commands"] = commands;
  st["maneuvers"] = maneuvers;
  st["drafts"] = draft_stats(c);
  ojson meta = ojson::object();
  for (const auto& [k, v] : db.all_meta()) meta[k] = v;
  st["provenance"] = meta;
  return st;
}

namespace {

// printf-style lines appended to `out`.
struct Text {
  std::string out;
  template <typename... Args>
  void add(const char* fmt, Args... args) {
    char line[256];
    std::snprintf(line, sizeof line, fmt, args...);
    out += line;
  }
};

// {"a": 1, "b": 2} -> "a 1, b 2"; `empty` for no entries.
std::string split_list(const ojson& m, const char* empty = "none") {
  std::string s;
  for (const auto& [k, v] : m.items()) s += (s.empty() ? "" : ", ") + k + " " + std::to_string(v.get<int64_t>());
  return s.empty() ? std::string(empty) : s;
}

}  // namespace

std::string format_rule_layer_stats(const ojson& st) {
  Text text;
  std::string& out = text.out;
  const auto add = [&](const char* fmt, auto... args) { text.add(fmt, args...); };
  // Which rules made these figures: the file and its version, as the manifest names them.
  const auto& pv = st["provenance"];
  const auto meta_text = [&](const char* key) {
    return pv.contains(key) && pv[key].is_string() ? pv[key].get<std::string>() : std::string("(not recorded)");
  };
  add("rules                  %s (file %s, sha256 %.12s)\n", meta_text("rules_version").c_str(),
      meta_text("rules_file").c_str(), meta_text("rules_sha256").c_str());
  add("frames                 %lld (%s) in %lld sequences; roadside frame missing: %lld\n",
      static_cast<long long>(st["frames"]["total"].get<int64_t>()), split_list(st["frames"]["by_split"]).c_str(),
      static_cast<long long>(st["frames"]["sequences"].get<int64_t>()),
      static_cast<long long>(st["frames"]["roadside_missing"].get<int64_t>()));
  add("CP examples            %lld (%s)\n", static_cast<long long>(st["cp_examples"]["total"].get<int64_t>()),
      split_list(st["cp_examples"]["by_split"]).c_str());
  const auto& ob = st["objects"];
  add("objects                %lld (%s)\n", static_cast<long long>(ob["total"].get<int64_t>()),
      split_list(ob["by_source"]).c_str());
  add("roadside-only share    %.1f%% of objects\n", 100.0 * ob["infra_only_share"].get<double>());
  const auto& rf = st["roadside_only_per_frame"];
  add("frames with roadside-only evidence  %lld (%.1f%%), median %.1f per frame\n",
      static_cast<long long>(rf["frames_with_any"].get<int64_t>()), 100.0 * rf["frames_with_any_share"].get<double>(),
      rf["median"].get<double>());
  add("motion states          %s\n", split_list(ob["by_motion_state"]).c_str());
  add("motion rule            %s (sequences)\n", split_list(st["motion_rule"]["by_rule"]).c_str());
  for (const auto& [note, n] : st["motion_rule"]["track_rule_notes"].items())
    add("  track rule, %lld sequence(s): %s\n", static_cast<long long>(n.get<int64_t>()), note.c_str());
  if (ob.contains("from_side_agreement")) {
    const auto& a = ob["from_side_agreement"];
    add("source view vs from_side  %lld of %lld agree (%.2f%%); from_side / source view: %s\n",
        static_cast<long long>(a["agree"].get<int64_t>()), static_cast<long long>(a["compared"].get<int64_t>()),
        100.0 * a["share"].get<double>(), split_list(a["by_pair"]).c_str());
  }
  out += "objects per class      (both / ego_only / infra_only / unmatched)\n";
  for (const auto& [cls, m] : ob["by_class_and_source"].items())
    add("  %-14s %6lld %6lld %6lld %6lld\n", cls.c_str(), static_cast<long long>(m.value("both", 0)),
        static_cast<long long>(m.value("ego_only", 0)), static_cast<long long>(m.value("infra_only", 0)),
        static_cast<long long>(m.value("unmatched", 0)));
  add("CDQA items             %lld\n", static_cast<long long>(st["cdqa"]["items"].get<int64_t>()));
  out += "eligible per scored / diagnostic task (eligible/items per split)\n";
  for (const auto& [task, m] : st["cdqa"]["eligible_by_task_and_split"].items()) {
    std::string s;
    for (const auto& [sp, v] : m.items())
      s += (s.empty() ? "" : ", ") + sp + " " + std::to_string(v["eligible"].get<int64_t>()) + "/" +
           std::to_string(v["items"].get<int64_t>());
    add("  %-26s %s\n", task.c_str(), s.c_str());
  }
  for (const auto& [task, m] : st["cdqa"]["exclusions"].items())
    for (const auto& [reason, n] : m.items())
      add("  excluded %-17s %5lld  %s\n", task.c_str(), static_cast<long long>(n.get<int64_t>()), reason.c_str());
  out += "commands (complete horizons)\n";
  for (const auto& [sp, m] : st["commands"].items()) add("  %-6s %s\n", sp.c_str(), split_list(m).c_str());
  out += "maneuver-QA references (A maintain, B slow, C brake, D change lane, E accelerate)\n";
  for (const auto& [sp, m] : st["maneuvers"].items()) add("  %-6s %s\n", sp.c_str(), split_list(m).c_str());
  const auto& d = st["drafts"];
  if (!d["layers"].empty()) {
    out += "drafts (current versions)\n";
    for (const auto& [layer, m] : d["layers"].items())
      add("  %-3s %6lld items, %6lld drafted (%lld pass every check, %lld kept with failures; %lld asked again)\n",
          layer.c_str(), static_cast<long long>(m.value("items", 0)), static_cast<long long>(m.value("drafted", 0)),
          static_cast<long long>(m.value("current_passed", 0)), static_cast<long long>(m.value("current_failed_checks", 0)),
          static_cast<long long>(m.value("asked_again", 0)));
    out += "checks passed / checked, per layer\n";
    for (const checks::Check c : checks::kAllChecks) {
      const std::string name(checks::check_name(c));
      if (!d["checks"].contains(name)) continue;
      std::string s;
      for (const auto& [layer, v] : d["checks"][name].items())
        s += (s.empty() ? "" : ", ") + layer + " " + std::to_string(v["passed"].get<int64_t>()) + "/" +
             std::to_string(v["checked"].get<int64_t>());
      add("  %-18s %s\n", name.c_str(), s.c_str());
    }
  }
  return out;
}

namespace {

constexpr std::array<const char*, 6> kRuleStates = {"parked", "stopped_at_signal", "going_straight",
                                                    "moving_slowly", "turning", "unknown"};

ojson confusion_block(const std::map<std::string, std::map<std::string, int64_t>>& cells) {
  ojson table = ojson::object(), per_state = ojson::object();
  int64_t total = 0, agree = 0;
  for (const char* row : kRuleStates) {
    if (!cells.count(row)) continue;
    ojson r = ojson::object();
    for (const char* col : kRuleStates) r[col] = cells.at(row).count(col) ? cells.at(row).at(col) : 0;
    table[row] = r;
  }
  for (const char* st : kRuleStates) {
    int64_t tp = 0, scripted = 0, called = 0;
    for (const auto& [row, cols] : cells)
      for (const auto& [col, n] : cols) {
        if (row == st) scripted += n;
        if (col == st) called += n;
        if (row == st && col == st) tp += n;
      }
    if (scripted == 0 && called == 0) continue;
    per_state[st] = {{"scripted", scripted}, {"called", called}, {"agree", tp},
                     {"precision", share(tp, called)}, {"recall", share(tp, scripted)}};
  }
  for (const auto& [row, cols] : cells)
    for (const auto& [col, n] : cols) {
      total += n;
      if (row == col) agree += n;
    }
  return {{"objects", total}, {"agreement", share(agree, total)}, {"table", table}, {"per_state", per_state}};
}

}  // namespace

ojson motion_confusion(WorkDb& db, const std::vector<TruthMotion>& truth) {
  std::map<std::pair<std::string, std::string>, const TruthMotion*> by_key;
  for (const auto& t : truth) by_key[{t.vehicle_frame, t.token}] = &t;
  // People and cones never queue in a lane (rules-v3): the map rule decides only the others.
  static const std::set<std::string> kNotVehicles = {"Pedestrian", "Barrowlist", "TrafficCone"};
  std::map<std::string, std::map<std::string, int64_t>> all, steady, vehicles;
  int64_t without_truth = 0;
  for (const auto& f : db.frames())
    for (const auto& o : db.objects(f.sample_id)) {
      auto it = by_key.find({f.vehicle_frame, o.coop_token});
      if (it == by_key.end()) {
        ++without_truth;
        continue;
      }
      const std::string called(motion_state_name(o.motion));
      ++all[it->second->behaviour][called];
      if (it->second->steady) ++steady[it->second->behaviour][called];
      if (!kNotVehicles.count(o.category_raw)) ++vehicles[it->second->behaviour][called];
    }
  return {{"all", confusion_block(all)},
          {"steady", confusion_block(steady)},
          {"vehicles_and_riders", confusion_block(vehicles)},
          {"objects_without_truth", without_truth},
          {"motion_rule", counts(db.conn(), "SELECT motion_rule, COUNT(*) FROM sequence_motion GROUP BY motion_rule "
                                            "ORDER BY motion_rule")}};
}

std::string format_motion_confusion(const ojson& m) {
  Text text;
  std::string& out = text.out;
  const auto add = [&](const char* fmt, auto... args) { text.add(fmt, args...); };
  add("motion states against the scripted behaviour (sequences per motion rule: %s)\n",
      split_list(m["motion_rule"], "not recorded").c_str());
  static constexpr std::array<const char*, 6> kShort = {"parked", "stopped", "straight", "slowly", "turning", "unknown"};
  const std::pair<const char*, const char*> blocks[] = {
      {"all", ""},
      {"steady", " (same behaviour over +-1.5 s, away from track ends)"},
      {"vehicles_and_riders", " (all but pedestrians, barrows and cones: the classes that can queue in a lane)"}};
  for (const auto& [which, what] : blocks) {
    const auto& b = m[which];
    add("%s: %lld objects, %.1f%% agree%s\n", which, static_cast<long long>(b["objects"].get<int64_t>()),
        100.0 * b["agreement"].get<double>(), what);
    add("  %-18s", "script \\ rule");
    for (const char* c : kShort) add(" %8s", c);
    add(" %9s %7s\n", "precision", "recall");
    for (const char* row : kRuleStates) {
      if (!b["table"].contains(row)) continue;
      add("  %-18s", row);
      for (const char* col : kRuleStates)
        add(" %8lld", static_cast<long long>(b["table"].contains(row) ? b["table"][row][col].get<int64_t>() : 0));
      if (b["per_state"].contains(row))
        add(" %8.1f%% %6.1f%%", 100.0 * b["per_state"][row]["precision"].get<double>(),
            100.0 * b["per_state"][row]["recall"].get<double>());
      out += "\n";
    }
  }
  if (m["objects_without_truth"].get<int64_t>() > 0)
    add("%lld objects have no truth row (a tree other than the truth's?)\n",
        static_cast<long long>(m["objects_without_truth"].get<int64_t>()));
  return out;
}

std::string format_check_failures(WorkDb& db, bool jsonl) {
  std::map<std::string, std::string> layer_of;
  for (const auto& it : items(db.conn())) layer_of[it.item_id] = it.layer;
  std::string out;
  for (const auto& v : current_versions(db.conn()))
    for (const auto& c : v.checks) {
      if (c.passed) continue;
      for (const auto& m : c.messages) {
        if (jsonl)
          out += ojson{{"item_id", v.item_id}, {"version_no", v.version_no}, {"layer", layer_of[v.item_id]},
                       {"draft_status", v.draft_status}, {"check", c.check}, {"message", m}}
                     .dump() +
                 "\n";
        else
          out += v.item_id + " v" + std::to_string(v.version_no) + ": " + c.check + ": " + m + "\n";
      }
    }
  return out;
}

}  // namespace covlm::db
