// `covlm review ...`: the human verification pass (docs/review.md). Every command goes through
// db/review_db.h, so a mark from a script, an import, the window and a merge obey the same rules.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/drafts/drafting.h"
#include "cli/commands.h"
#include "cli/review_hooks.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"

namespace covlm::cli {
namespace {

using json = nlohmann::json;

void add_filters(CLI::App* app, db::StatusFilter& f) {
  app->add_option("--layer", f.layer, "L2, L3 or L4");
  app->add_option("--split", f.split, "train or val");
  app->add_option("--status", f.status, "pending, pass, reject, regenerating");
  app->add_option("--template", f.template_id, "an L3 template id");
  app->add_option("--sample", f.sample_id, "one frame's items");
}

std::vector<std::string> split_categories(const std::string& s) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == ';' || c == ',' || c == '|') {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else if (c != ' ' && c != '"' && c != '[' && c != ']') {
      cur.push_back(c);
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

// CSV with a header row (item_id, reviewer, verdict, categories, note); quoted fields may hold
// commas and doubled quotes.
std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows(1);
  std::string field;
  bool quoted = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') field.push_back('"'), ++i;
      else if (c == '"') quoted = false;
      else field.push_back(c);
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      rows.back().push_back(field);
      field.clear();
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      rows.back().push_back(field);
      field.clear();
      rows.emplace_back();
    } else {
      field.push_back(c);
    }
  }
  if (!field.empty() || !rows.back().empty()) rows.back().push_back(field);
  while (!rows.empty() && (rows.back().empty() || (rows.back().size() == 1 && rows.back()[0].empty()))) rows.pop_back();
  return rows;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

db::Verdict parse_verdict(const std::string& v, const std::string& where) {
  if (v == "pass") return db::Verdict::Pass;
  if (v == "reject") return db::Verdict::Reject;
  throw std::runtime_error(where + ": field 'verdict': expected pass or reject, got '" + v + "'");
}

std::vector<db::DecisionInput> read_decision_file(const std::string& path, const std::string& default_reviewer,
                                                  bool audit) {
  const std::string text = slurp(path);
  std::vector<db::DecisionInput> out;
  auto finish = [&](db::DecisionInput d, const std::string& where) {
    if (d.reviewer.empty()) d.reviewer = default_reviewer;
    if (d.item_id.empty()) throw std::runtime_error(where + ": field 'item_id': missing");
    if (d.reviewer.empty()) throw std::runtime_error(where + ": field 'reviewer': missing (or pass --reviewer)");
    d.source = "import";
    d.audit = audit;
    if (audit) d.version_no = 1;
    out.push_back(std::move(d));
  };
  const bool is_csv = path.size() >= 4 && path.substr(path.size() - 4) == ".csv";
  if (is_csv) {
    const auto rows = parse_csv(text);
    if (rows.empty()) return out;
    std::map<std::string, size_t> col;
    for (size_t i = 0; i < rows[0].size(); ++i) col[rows[0][i]] = i;
    for (const char* need : {"item_id", "verdict"})
      if (!col.count(need)) throw std::runtime_error(path + ": header: expected a column '" + need + "'");
    for (size_t r = 1; r < rows.size(); ++r) {
      const std::string where = path + ":" + std::to_string(r + 1);
      auto get = [&](const char* k) { return col.count(k) && col[k] < rows[r].size() ? rows[r][col[k]] : ""; };
      db::DecisionInput d;
      d.item_id = get("item_id");
      d.reviewer = get("reviewer");
      d.verdict = parse_verdict(get("verdict"), where);
      d.categories = split_categories(get("categories"));
      d.note = get("note");
      if (!get("decided_at").empty()) d.decided_at = get("decided_at");
      finish(std::move(d), where);
    }
    return out;
  }
  std::stringstream ss(text);
  int line_no = 0;
  for (std::string line; std::getline(ss, line);) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    const json j = json::parse(line, nullptr, false);
    if (!j.is_object()) throw std::runtime_error(where + ": expected one JSON object per line");
    db::DecisionInput d;
    d.item_id = j.value("item_id", "");
    d.reviewer = j.value("reviewer", "");
    d.verdict = parse_verdict(j.value("verdict", ""), where);
    if (j.contains("categories")) {
      if (j["categories"].is_array()) {
        for (const auto& c : j["categories"]) d.categories.push_back(c.is_string() ? c.get<std::string>() : c.dump());
      } else {
        d.categories = split_categories(j["categories"].is_string() ? j["categories"].get<std::string>() : j["categories"].dump());
      }
    }
    d.note = j.value("note", "");
    d.decided_at = j.value("decided_at", "");
    finish(std::move(d), where);
  }
  return out;
}

int Mark(int argc, char** argv) {
  CLI::App app{"Record a decision on one or more items (durable when this returns).", "covlm review mark"};
  std::string work, reviewer, note;
  std::vector<std::string> items, categories;
  bool pass = false, reject = false, audit = false;
  app.add_option("items", items, "item ids, e.g. val_000123.L3.maneuver_choice")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "your name")->required();
  app.add_flag("--pass", pass, "the item passes");
  app.add_flag("--reject", reject, "the item is rejected (needs --category)");
  app.add_option("--category", categories, "issue category: 1-6 or scene_overview, critical_objects, "
                                           "decision_reasoning, action, image_grounding, other (repeatable)");
  app.add_option("--note", note, "a note for the correction or regeneration");
  app.add_flag("--audit", audit, "an audit decision on the first-pass version, kept apart from the review");
  CLI11_PARSE(app, argc, argv);
  if (pass == reject) throw CLI::ValidationError("verdict", "give exactly one of --pass and --reject");
  db::WorkDb w(work);
  if (audit) check_audit_items(w.conn(), items);
  std::vector<db::DecisionInput> ds;
  for (const auto& it : items) {
    db::DecisionInput d;
    d.item_id = it;
    d.reviewer = reviewer;
    d.verdict = pass ? db::Verdict::Pass : db::Verdict::Reject;
    d.categories = categories;
    d.note = note;
    d.audit = audit;
    if (audit) d.version_no = 1;
    ds.push_back(std::move(d));
  }
  const auto written = db::record_decisions(w.conn(), ds);
  for (const auto& d : written)
    std::printf("%s version %d: %s%s by %s\n", d.item_id.c_str(), d.version_no, d.verdict.c_str(),
                d.categories.empty() ? "" : (" (" + json(d.categories).dump() + ")").c_str(), d.reviewer.c_str());
  return 0;
}

int Import(int argc, char** argv) {
  CLI::App app{"Import decisions from JSONL (one object per line: item_id, reviewer, verdict, categories, note) or "
               "CSV with those columns. All or nothing.",
               "covlm review import"};
  std::string work, file, reviewer;
  bool audit = false;
  app.add_option("file", file, "decisions (.jsonl or .csv)")->required()->check(CLI::ExistingFile);
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "reviewer for rows without one");
  app.add_flag("--audit", audit, "audit decisions (first-pass versions)");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  const auto ds = read_decision_file(file, reviewer, audit);
  if (audit) {
    std::vector<std::string> ids;
    for (const auto& d : ds) ids.push_back(d.item_id);
    check_audit_items(w.conn(), ids);
  }
  const auto written = db::record_decisions(w.conn(), ds);
  std::printf("imported %zu decision(s) from %s\n", written.size(), file.c_str());
  return 0;
}

int Status(int argc, char** argv) {
  CLI::App app{"Counts by layer and status, by reviewer, by issue category.", "covlm review status"};
  std::string work;
  bool as_json = false, list = false;
  db::StatusFilter f;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  add_filters(&app, f);
  app.add_flag("--json", as_json, "print JSON");
  app.add_flag("--list", list, "list the matching items");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  const auto st = db::item_statuses(w.conn(), f);
  nlohmann::ordered_json out;
  std::map<std::string, std::map<std::string, int64_t>> by_layer;
  for (const auto& s : st) ++by_layer[s.layer][s.status];
  std::map<std::string, std::map<std::string, int64_t>> by_reviewer;
  std::map<std::string, int64_t> by_category;
  for (const auto& d : db::decisions(w.conn())) {
    ++by_reviewer[d.reviewer][d.verdict];
    for (const auto& c : d.categories) ++by_category[c];
  }
  out["items"] = static_cast<int64_t>(st.size());
  out["by_layer_and_status"] = by_layer;
  out["decisions_by_reviewer"] = by_reviewer;
  out["reject_categories"] = by_category;
  if (as_json) {
    if (list) {
      json rows = json::array();
      for (const auto& s : st) rows.push_back({{"item_id", s.item_id}, {"status", s.status}, {"version", s.version_no}});
      out["list"] = rows;
    }
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }
  std::printf("%zu item(s)\n", st.size());
  for (const auto& [layer, m] : by_layer) {
    std::printf("  %-3s", layer.c_str());
    for (const auto& [k, n] : m) std::printf("  %s %lld", k.c_str(), static_cast<long long>(n));
    std::printf("\n");
  }
  if (!by_reviewer.empty()) std::printf("decisions by reviewer\n");
  for (const auto& [r, m] : by_reviewer) {
    std::printf("  %-16s", r.c_str());
    for (const auto& [k, n] : m) std::printf("  %s %lld", k.c_str(), static_cast<long long>(n));
    std::printf("\n");
  }
  if (!by_category.empty()) std::printf("reject categories\n");
  for (const auto& [k, n] : by_category) std::printf("  %-20s %lld\n", k.c_str(), static_cast<long long>(n));
  if (list)
    for (const auto& s : st) std::printf("%s\t%s\tv%d\n", s.item_id.c_str(), s.status.c_str(), s.version_no);
  return 0;
}

int Correct(int argc, char** argv) {
  CLI::App app{"Save a reviewer's correction as a new version (the checks run on it).", "covlm review correct"};
  std::string work, reviewer, item, file, note;
  app.add_option("item", item, "item id")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "your name")->required();
  app.add_option("--content", file, "the corrected annotation (JSON, the same fields as the draft)")
      ->required()->check(CLI::ExistingFile);
  app.add_option("--note", note, "what was corrected");
  CLI11_PARSE(app, argc, argv);
  int v = 0;
  {
    db::WorkDb w(work);
    v = db::add_correction(w.conn(), item, reviewer, slurp(file), note);
  }
  DraftOptions o;
  o.work_db = work;
  o.log = nullptr;
  run_check_stage(o);
  db::WorkDb w(work);
  const auto cur = db::current_version(w.conn(), item);
  std::printf("%s: version %d saved (%s)\n", item.c_str(), v, cur ? cur->draft_status.c_str() : "?");
  if (cur)
    for (const auto& c : cur->checks)
      for (const auto& m : c.messages) std::printf("  %s: %s\n", c.check.c_str(), m.c_str());
  return 0;
}

int Regenerate(int argc, char** argv) {
  CLI::App app{"Draft new versions of rejected items, with the reviewers' categories and notes in the prompt.",
               "covlm review regenerate"};
  std::string work, reviewer = "covlm", note;
  std::vector<std::string> items;
  DraftOptions o;
  vlm::ClientConfig& c = o.client;
  c.base_urls.clear();
  app.add_option("items", items, "items to queue first (default: every rejected item)");
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "who asks (recorded with the request)");
  app.add_option("--note", note, "a note for the queued items");
  app.add_option("--drafter", o.drafter, "http or offline")->required()->check(CLI::IsMember({"http", "offline"}));
  app.add_option("--spd", o.spd_root, "dataset root (default: the one recorded in the work database)");
  app.add_option("--vlm-url", c.base_urls, "server base URL, repeatable");
  app.add_option("--model", c.model, "served model name");
  app.add_option("--api-key-env", c.api_key_env, "NAME of the variable holding the API key");
  app.add_option("--max-in-flight", c.max_in_flight, "requests in flight");
  app.add_option("--image-budget", o.image_pixel_budget, "pixels per image");
  CLI11_PARSE(app, argc, argv);
  if (c.base_urls.empty()) c.base_urls = {"http://127.0.0.1:8000"};
  if (o.drafter == "http" && c.model.empty()) throw CLI::ValidationError("--model", "the http drafter needs the model name");
  o.work_db = work;
  o.regenerate = true;
  {
    db::WorkDb w(work);
    if (o.spd_root.empty())
      if (auto root = w.meta("spd_root")) o.spd_root = *root;
    std::set<std::string> open;
    for (const auto& r : db::open_regeneration_requests(w.conn())) open.insert(r.item_id);
    if (items.empty()) {
      db::StatusFilter f;
      f.status = "reject";
      for (const auto& s : db::item_statuses(w.conn(), f)) items.push_back(s.item_id);
    }
    for (const auto& it : items) {
      if (open.count(it)) continue;
      std::string why = note;
      if (why.empty())
        for (const auto& d : db::decisions(w.conn(), it))
          if (d.verdict == "reject" && !d.note.empty()) why = d.note;
      db::request_regeneration(w.conn(), it, reviewer, why);
    }
  }
  const DraftReport r = run_drafts(o);
  std::printf("regenerated %lld of %lld item(s) (%lld pass the checks); %lld without a draft\n",
              static_cast<long long>(r.drafted), static_cast<long long>(r.items), static_cast<long long>(r.passed),
              static_cast<long long>(r.no_draft));
  return r.no_draft ? 3 : 0;
}

int ExportDecisions(int argc, char** argv) {
  CLI::App app{"Write every decision as JSONL (or CSV), oldest first.", "covlm review export-decisions"};
  std::string work, out, format = "jsonl";
  bool audit = false;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "output file ('-' for stdout)")->required();
  app.add_option("--format", format, "jsonl or csv")->check(CLI::IsMember({"jsonl", "csv"}));
  app.add_flag("--audit", audit, "the audit decisions instead of the review's");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  std::string text;
  auto csv = [](const std::string& s) {
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  if (format == "csv") text = "item_id,version,reviewer,round,verdict,categories,note,source,decided_at,uid\n";
  for (const auto& d : db::decisions(w.conn(), "", audit)) {
    if (format == "csv") {
      std::string cats;
      for (const auto& c : d.categories) cats += (cats.empty() ? "" : ";") + c;
      text += csv(d.item_id) + "," + std::to_string(d.version_no) + "," + csv(d.reviewer) + "," + std::to_string(d.round) +
              "," + d.verdict + "," + csv(cats) + "," + csv(d.note) + "," + d.source + "," + d.decided_at + "," + d.uid + "\n";
    } else {
      nlohmann::ordered_json j = {{"item_id", d.item_id}, {"version", d.version_no}, {"reviewer", d.reviewer},
                                  {"round", d.round},     {"verdict", d.verdict},    {"categories", d.categories},
                                  {"note", d.note},       {"source", d.source},      {"decided_at", d.decided_at},
                                  {"uid", d.uid}};
      text += j.dump() + "\n";
    }
  }
  if (out == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
  } else {
    const std::string tmp = out + ".partial";
    {
      std::ofstream f(tmp, std::ios::binary);
      f << text;
      if (!f) throw std::runtime_error(out + ": cannot write");
    }
    std::filesystem::rename(tmp, out);
    std::fprintf(stderr, "wrote %s\n", out.c_str());
  }
  return 0;
}

int Checkout(int argc, char** argv) {
  CLI::App app{"Copy the work database for a reviewer who works offline; `review merge` brings the decisions back.",
               "covlm review checkout"};
  std::string work, out;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "the copy (must not exist)")->required();
  CLI11_PARSE(app, argc, argv);
  if (std::filesystem::exists(out)) throw std::runtime_error(out + ": exists; choose a new file");
  db::WorkDb w(work);
  // VACUUM INTO writes a consistent snapshot even while others write to the database.
  db::Statement s(w.conn(), "VACUUM INTO ?");
  s.bind(1, out).run();
  std::printf("checked out %s to %s\n", work.c_str(), out.c_str());
  return 0;
}

int Merge(int argc, char** argv) {
  CLI::App app{"Append the decisions and corrections of a reviewer's copy; never overwrites; reports conflicts.",
               "covlm review merge"};
  std::string work, from;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--from", from, "the reviewer's copy")->required()->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  { db::WorkDb migrate_copy(from); }  // an older copy gets the current schema first
  const auto r = db::merge_decisions(w.conn(), from);
  std::printf("merged %s: %lld decision(s) appended, %lld already present, %lld correction(s) appended, %zu conflict(s)\n",
              from.c_str(), static_cast<long long>(r.appended), static_cast<long long>(r.already_present),
              static_cast<long long>(r.corrections_appended), r.conflicts.size());
  for (const auto& c : r.conflicts) std::printf("  conflict: %s\n", c.c_str());
  return r.conflicts.empty() ? 0 : 4;
}

int Register(int argc, char** argv) {
  CLI::App app{"Register reviewers by name.", "covlm review register"};
  std::string work;
  std::vector<std::string> names;
  app.add_option("names", names, "reviewer names")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  for (const auto& n : names) db::register_reviewer(w.conn(), n);
  for (const auto& n : db::reviewers(w.conn())) std::printf("%s\n", n.c_str());
  return 0;
}

struct Sub {
  const char* name;
  int (*run)(int, char**);
  const char* summary;
};

const Sub kSubs[] = {
    {"sheets", RunReviewSheets, "render review sheets offscreen (EGL) to PNG"},
    {"mark", Mark, "record pass / reject (with categories) for items"},
    {"import", Import, "import decisions from JSONL or CSV"},
    {"status", Status, "counts by layer, status, reviewer, category"},
    {"correct", Correct, "save a correction as a new version"},
    {"regenerate", Regenerate, "draft new versions of rejected items"},
    {"export-decisions", ExportDecisions, "write the decisions as JSONL or CSV"},
    {"checkout", Checkout, "copy the work database for offline review"},
    {"merge", Merge, "append a copy's decisions; report conflicts"},
    {"register", Register, "register reviewers"},
};

}  // namespace

int RunReview(int argc, char** argv) {
  if (argc >= 2) {
    const std::string first = argv[1];
    for (const auto& s : kSubs)
      if (first == s.name) return s.run(argc - 1, argv + 1);
    if (first == "--help" || first == "-h") {
      std::printf("covlm review --work FILE.db --reviewer NAME [filters]   open the review window\n\n");
      for (const auto& s : kSubs) std::printf("covlm review %-17s %s\n", s.name, s.summary);
      return 0;
    }
  }
  return RunReviewWindow(argc, argv);
}

}  // namespace covlm::cli
