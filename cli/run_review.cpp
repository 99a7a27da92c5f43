// `covlm review ...`: the human verification pass (docs/review.md). Every command goes through
// db/review_db.h, so a mark from a script, an import, the window and a merge obey the same rules.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/drafts/drafting.h"
#include "cli/commands.h"
#include "cli/dispatch.h"
#include "cli/review_hooks.h"
#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/review_files.h"
#include "db/work_db.h"
#include "review/window/correction.h"

namespace covlm::cli {
namespace {

using json = nlohmann::json;

void add_filters(CLI::App* app, db::StatusFilter& f) {
  app->add_option("--layer", f.layer, "L2, L3 or L4");
  app->add_option("--split", f.split, "train or val");
  app->add_option("--status", f.status, db::review_status_names());
  app->add_option("--template", f.template_id, "an L3 template id");
  app->add_option("--sample", f.sample_id, "one frame's items");
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int Mark(int argc, char** argv) {
  CLI::App app{"Record a decision on one or more items (durable when this returns).", "covlm review mark"};
  std::string work, reviewer, note, override_note;
  std::vector<std::string> items, categories;
  bool pass = false, reject = false, audit = false, new_reviewer = false;
  std::optional<int> version;
  app.add_option("items", items, "item ids, e.g. val_000123.L3.maneuver_choice")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "your registered name")->required();
  app.add_flag("--new-reviewer", new_reviewer, "register --reviewer now (also a name close to a registered one)");
  app.add_flag("--pass", pass, "the item passes");
  app.add_flag("--reject", reject, "the item is rejected (needs --category)");
  app.add_option("--category", categories, "issue category: " + db::issue_category_help() + " (repeatable)");
  app.add_option("--note", note, "a note for the correction or regeneration");
  app.add_option("--version", version, "the version judged (default: the current one; the audit: 1)");
  app.add_option("--override-checks", override_note, "pass a version that fails its checks, saying why");
  app.add_flag("--audit", audit, "an audit decision on the first-pass version, kept apart from the review");
  CLI11_PARSE(app, argc, argv);
  if (pass == reject) throw CLI::ValidationError("verdict", "give exactly one of --pass and --reject");
  db::WorkDb w(work);
  std::vector<db::DecisionInput> ds;
  for (const auto& it : items) {
    db::DecisionInput d;
    d.item_id = it;
    d.reviewer = reviewer;
    d.new_reviewer = new_reviewer;
    d.verdict = pass ? db::Verdict::Pass : db::Verdict::Reject;
    d.categories = categories;
    d.note = note;
    d.override_checks = override_note;
    d.version_no = version;
    d.audit = audit;
    ds.push_back(std::move(d));
  }
  const auto written = db::record_decisions(w.conn(), ds);
  for (const auto& d : written)
    std::printf("%s version %d: %s%s%s by %s\n", d.item_id.c_str(), d.version_no, d.verdict.c_str(),
                d.categories.empty() ? "" : (" (" + json(d.categories).dump() + ")").c_str(),
                d.override_checks.empty() ? "" : " overriding failing checks", d.reviewer.c_str());
  return 0;
}

int Import(int argc, char** argv) {
  CLI::App app{"Import decisions from JSONL (one object per line) or CSV with a header row: item_id, verdict and "
               "optionally reviewer, categories, note, decided_at, version, content_sha256, override_checks, uid, retracted_at "
               "(docs/review.md). All or nothing; a decision already stored (by uid) is skipped.",
               "covlm review import"};
  std::string work, file, reviewer;
  bool audit = false, new_reviewer = false;
  app.add_option("file", file, "decisions (.jsonl or .csv)")->required()->check(CLI::ExistingFile);
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "reviewer for rows without one");
  app.add_flag("--new-reviewer", new_reviewer, "register the file's reviewers that are not registered yet");
  app.add_flag("--audit", audit, "audit decisions (first-pass versions)");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  const auto r = db::import_decision_file(w.conn(), file, reviewer, audit, new_reviewer);
  std::printf("imported %lld decision(s) from %s (%lld already present)", static_cast<long long>(r.imported),
              file.c_str(), static_cast<long long>(r.already_present));
  if (r.retracted > 0) std::printf("; %lld retracted, as the file says", static_cast<long long>(r.retracted));
  std::printf("\n");
  return 0;
}

int Status(int argc, char** argv) {
  CLI::App app{"Counts by layer and status, by reviewer, by issue category; the filters apply to every section, "
               "and each reviewer counts once per item (their latest decision on its current version).",
               "covlm review status"};
  std::string work;
  bool as_json = false, list = false;
  db::StatusFilter f;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  add_filters(&app, f);
  app.add_flag("--json", as_json, "print JSON");
  app.add_flag("--list", list, "list the matching items");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work, db::Connection::ReadOnly{});
  const db::ReviewSummary r = db::review_summary(w.conn(), f);
  nlohmann::ordered_json out;
  out["items"] = r.items;
  out["by_layer_and_status"] = r.by_layer_and_status;
  out["decisions_by_reviewer"] = r.by_reviewer;
  out["reject_categories"] = r.reject_categories;
  out["check_overrides"] = r.overrides;
  out["conflicts"] = r.conflicts;
  if (as_json) {
    if (list) {
      json rows = json::array();
      for (const auto& s : r.statuses)
        rows.push_back({{"item_id", s.item_id}, {"status", s.status}, {"version", s.version_no}});
      out["list"] = rows;
    }
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }
  std::printf("%lld item(s)\n", static_cast<long long>(r.items));
  for (const auto& [layer, m] : r.by_layer_and_status) {
    std::printf("  %-3s", layer.c_str());
    for (const auto& [k, n] : m) std::printf("  %s %lld", k.c_str(), static_cast<long long>(n));
    std::printf("\n");
  }
  if (!r.by_reviewer.empty()) std::printf("latest decisions by reviewer\n");
  for (const auto& [who, m] : r.by_reviewer) {
    std::printf("  %-16s", who.c_str());
    for (const auto& [k, n] : m) std::printf("  %s %lld", k.c_str(), static_cast<long long>(n));
    std::printf("\n");
  }
  if (!r.reject_categories.empty()) std::printf("reject categories\n");
  for (const auto& [k, n] : r.reject_categories) std::printf("  %-20s %lld\n", k.c_str(), static_cast<long long>(n));
  if (r.overrides) std::printf("passes overriding failing checks: %lld\n", static_cast<long long>(r.overrides));
  if (!r.conflicts.empty()) std::printf("unresolved merge conflicts\n");
  for (const auto& c : r.conflicts) std::printf("  %s\n", c.c_str());
  if (list)
    for (const auto& s : r.statuses) std::printf("%s\t%s\tv%d\n", s.item_id.c_str(), s.status.c_str(), s.version_no);
  return 0;
}

int Correct(int argc, char** argv) {
  CLI::App app{"Save a reviewer's correction as a new version and run every check on it. Exits 5 when a check "
               "fails (the version is kept, marked failed_checks; passing it needs --override-checks).",
               "covlm review correct"};
  std::string work, reviewer, item, file, note;
  bool new_reviewer = false;
  app.add_option("item", item, "item id")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "your registered name")->required();
  app.add_flag("--new-reviewer", new_reviewer, "register --reviewer now");
  app.add_option("--content", file, "the corrected annotation (JSON, the same fields as the draft)")
      ->required()->check(CLI::ExistingFile);
  app.add_option("--note", note, "what was corrected");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  if (new_reviewer) db::register_reviewer(w.conn(), reviewer, /*allow_similar=*/true);
  const review::CorrectionResult r = review::save_correction(w, item, reviewer, slurp(file), note);
  std::printf("%s: version %d saved (%s)\n", item.c_str(), r.version_no,
              !r.checked ? "unchecked" : r.passed ? "passed" : "failed_checks");
  for (const auto& c : r.checks)
    for (const auto& m : c.messages) std::printf("  %s: %s\n", c.check.c_str(), m.c_str());
  if (!r.checked) {
    std::fprintf(stderr, "covlm review correct: the checks could not run: %s\n", r.error.c_str());
    return 5;
  }
  if (!r.passed) {
    std::fprintf(stderr, "covlm review correct: version %d fails its checks; it stays failing and can only be passed "
                         "with --override-checks \"why\"\n", r.version_no);
    return 5;
  }
  return 0;
}

int Regenerate(int argc, char** argv) {
  CLI::App app{"Draft new versions of rejected items, with the reviewers' categories and notes in the prompt.",
               "covlm review regenerate"};
  std::string work, reviewer, note;
  std::vector<std::string> items;
  bool any_status = false;
  DraftOptions o;
  vlm::ClientConfig& c = o.client;
  c.base_urls.clear();
  app.add_option("items", items, "items to queue first (default: every rejected item)");
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", reviewer, "who asks (a registered name, recorded with the request)")->required();
  app.add_flag("--any-status", any_status, "also redraft the given items when they are not rejected");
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
    db::request_regenerations(w.conn(), items, reviewer, note, any_status);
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
  bool audit = false, force = false;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "output file ('-' for stdout)")->required();
  app.add_option("--format", format, "jsonl or csv")->check(CLI::IsMember({"jsonl", "csv"}));
  app.add_flag("--audit", audit, "the audit decisions instead of the review's");
  app.add_flag("--force", force, "with --audit: read them while an audit is open (recorded in the database)");
  CLI11_PARSE(app, argc, argv);
  if (audit) {
    db::WorkDb probe(work, db::Connection::ReadOnly{});
    if (const auto open = db::open_audit_samples(probe.conn()); !open.empty()) {
      std::string m;
      for (const auto& o : open) m += (m.empty() ? "" : "; ") + o;
      if (!force)
        throw db::AuditError("the audit is open (" + m + "): its decisions are read once both auditors finished, "
                             "or with --force, which is recorded");
      db::WorkDb rw(work);
      db::record_forced_audit_read(rw.conn(), "review export-decisions --audit --force");
      std::fprintf(stderr, "covlm review export-decisions: reading an open audit (%s); recorded\n", m.c_str());
    }
  }
  db::WorkDb w(work, db::Connection::ReadOnly{});
  const std::string text = db::decisions_text(db::decisions(w.conn(), "", audit), format);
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
  db::WorkDb w(work, db::Connection::ReadOnly{});
  db::checkout_copy(w.conn(), out);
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
  // Read-only first: a file that is not a work database (an empty one, say) is refused, never
  // given a schema. An older copy then gets the current schema.
  { db::WorkDb probe(from, db::Connection::ReadOnly{}); }
  db::WorkDb w(work);
  { db::WorkDb migrate_copy(from); }
  const auto r = db::merge_decisions(w.conn(), from);
  // The copy's check results are not trusted: every version it brought in is checked here.
  size_t unchecked = 0;
  for (const auto& [item, no] : r.to_check) {
    const review::CorrectionResult c = review::recheck_version(w, item, no);
    if (!c.checked) {
      ++unchecked;
      std::fprintf(stderr, "covlm review merge: %s version %d stays unchecked: %s\n", item.c_str(), no, c.error.c_str());
    }
  }
  std::printf("merged %s: %lld decision(s) appended, %lld already present, %lld version(s) appended (%lld under a new "
              "number), %zu refused, %zu unresolved conflict(s)\n",
              from.c_str(), static_cast<long long>(r.appended), static_cast<long long>(r.already_present),
              static_cast<long long>(r.corrections_appended), static_cast<long long>(r.renumbered), r.refused.size(),
              r.conflicts.size());
  for (const auto& c : r.refused) std::printf("  refused: %s\n", c.c_str());
  for (const auto& c : r.conflicts) std::printf("  conflict: %s\n", c.c_str());
  return r.conflicts.empty() && r.refused.empty() && unchecked == 0 ? 0 : 4;
}

int Register(int argc, char** argv) {
  CLI::App app{"Register reviewers by name (case-sensitive; a name close to a registered one needs --new-reviewer).",
               "covlm review register"};
  std::string work;
  std::vector<std::string> names;
  bool new_reviewer = false;
  app.add_option("names", names, "reviewer names")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_flag("--new-reviewer", new_reviewer, "register even a name close to a registered one (a different person)");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb w(work);
  for (const auto& n : names) db::register_reviewer(w.conn(), n, new_reviewer);
  for (const auto& n : db::reviewers(w.conn())) std::printf("%s\n", n.c_str());
  return 0;
}

constexpr Subcommand kReviewCommands[] = {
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
  // Without a sub-command: the review window (its options are RunReviewWindow's).
  return dispatch("covlm review", "", kReviewCommands, argc, argv, RunReviewWindow);
}

}  // namespace covlm::cli
