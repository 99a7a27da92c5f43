#include "exports/release.h"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <unordered_map>
#include <utility>

#include "builder/frame/frame_context.h"
#include "builder/drafts/evaluate.h"
#include "builder/layers/categories.h"
#include "builder/layers/layer.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/spd/writer.h"
#include "builder/util/sha256.h"
#include "covlm/version.h"
#include "db/review_db.h"
#include "db/stats.h"
#include "db/work_db.h"
#include "exports/evidence_figure.h"
#include "exports/l1_files.h"
#include "exports/public_index.h"
#include "exports/release_controls.h"
#include "exports/release_target.h"
#include "exports/release_views.h"
#include "builder/geometry/label_placement.h"
#include "eval/cdqa_baselines.h"

namespace covlm::exports {
namespace {

using json = nlohmann::json;

constexpr const char* kL2Dir = "l2_scene_v1";
constexpr const char* kL3Dir = "l3_vlm_qa_v1";
constexpr const char* kL4Dir = "l4_cot_v1";
constexpr const char* kCpReferences = "cp_eval/references.jsonl";
constexpr const char* kIndexProvenance = "index_provenance.jsonl";
constexpr std::array<const char*, 3> kStatuses = {"pass", "pending", "reject"};
// The paper's five consistency checks (Table "Annotation validation"), as db::CheckRecord names them.
constexpr std::array<const char*, 5> kFiveChecks = {"schema", "direction", "object_source", "target_separation",
                                                    "future_exclusion"};

// One snapshot for the whole export: a drafting or review process committing meanwhile must not
// leave the release half old, half new.
class ReadSnapshot {
 public:
  explicit ReadSnapshot(db::Connection& c) : c_(c) { c_.exec("BEGIN"); }
  ~ReadSnapshot() {
    try {
      c_.exec("COMMIT");
    } catch (...) {
    }
  }
  ReadSnapshot(const ReadSnapshot&) = delete;
  ReadSnapshot& operator=(const ReadSnapshot&) = delete;

 private:
  db::Connection& c_;
};

std::string meta_value(const std::map<std::string, std::string>& meta, const char* key) {
  auto it = meta.find(key);
  return it == meta.end() ? std::string() : it->second;
}

// A file the database was built with, copied into templates/ and hashed into the manifest.
struct UsedFile {
  std::string role;     // rules, cdqa_templates, eval_bundle, draft_prompts, split
  std::string version;  // as the database recorded it ("" when the file has none)
  fs::path source;
  std::string sha256;
  std::string copy_name;  // under templates/
};

UsedFile used_file(const std::string& role, const std::string& version, const fs::path& path,
                   const std::string& recorded_sha) {
  if (!fs::is_regular_file(path))
    throw std::runtime_error(path.string() + ": not found (the " + role +
                             " file the work database was built with; pass its folder or path)");
  UsedFile u{role, version, path, sha256_file_hex(path), path.filename().string()};
  if (u.sha256 != recorded_sha)
    throw std::runtime_error(path.string() + ": sha256 " + u.sha256 + " differs from " + recorded_sha +
                             ", which the work database recorded for its " + role +
                             " file; pass the file it was built with");
  return u;
}

std::vector<UsedFile> files_used(const std::map<std::string, std::string>& meta, const ReleaseOptions& o,
                                 const fs::path& tdir) {
  const std::string rules_version = meta_value(meta, "rules_version");
  if (rules_version.empty() || meta_value(meta, "templates_version").empty())
    throw std::runtime_error(o.work_db.string() + ": no rules or templates recorded: run covlm build first");
  std::vector<UsedFile> out;
  out.push_back(used_file("rules", rules_version,
                          o.rules_file.empty() ? tdir / (rules_version + ".json") : o.rules_file,
                          meta_value(meta, "rules_sha256")));
  // load_templates() reads these two names from the folder.
  out.push_back(used_file("cdqa_templates", meta_value(meta, "templates_version"), tdir / "cdqa-templates-v1.json",
                          meta_value(meta, "templates_sha256")));
  out.push_back(used_file("eval_bundle", meta_value(meta, "eval_bundle_version"), tdir / "cdqa-eval-bundle-v1.json",
                          meta_value(meta, "eval_bundle_sha256")));
  if (const std::string pv = meta_value(meta, "prompts_version"); !pv.empty())
    out.push_back(used_file("draft_prompts", pv, o.prompts_file.empty() ? tdir / (pv + ".json") : o.prompts_file,
                            meta_value(meta, "prompts_sha256")));
  // The recorded split path is this machine's; the same file under the templates folder will do.
  fs::path split = meta_value(meta, "split_file");
  const std::string split_sha = meta_value(meta, "split_sha256");
  if (split.empty() || !fs::is_regular_file(split) || sha256_file_hex(split) != split_sha) {
    const fs::path alt = tdir / (split.empty() ? fs::path("spd-sequence-split.json") : split.filename());
    if (fs::is_regular_file(alt)) split = alt;
  }
  out.push_back(used_file("split", "", split, split_sha));
  return out;
}

// The release's three statuses from the review's: rejected and regenerating items wait for a
// new version; undrafted and conflicted ones are not decided.
std::string release_status(db::ReviewStatus s) {
  switch (s) {
    case db::ReviewStatus::Pass: return "pass";
    case db::ReviewStatus::Reject:
    case db::ReviewStatus::Regenerating: return "reject";
    case db::ReviewStatus::Undrafted:
    case db::ReviewStatus::Pending:
    case db::ReviewStatus::Conflict: return "pending";
  }
  return "pending";
}

std::string status_of(const ReleaseOptions& o, const db::ItemVersion& v) {
  if (!o.review_status) return "pending";
  std::string s = o.review_status(v);
  if (s != "pass" && s != "reject" && s != "pending")
    throw std::runtime_error("review status of " + v.item_id + " version " + std::to_string(v.version_no) + ": '" + s +
                             "' (expected pass, reject or pending)");
  return s;
}

struct Version {
  db::ItemVersion v;
  std::string status;
  bool included = false;
  bool evaluated = false;
};

json version_provenance(const db::ItemVersion& v) {
  json checks = json::object();
  for (const auto& c : v.checks) checks[c.check] = c.passed;
  return {{"version_no", v.version_no},
          {"origin", v.origin},
          {"drafter", v.drafter},
          {"model", v.model},
          {"server_model", v.server_model.empty() ? json() : json(v.server_model)},
          {"prompts_version", v.prompts_version.empty() ? json() : json(v.prompts_version)},
          {"prompt_sha256", v.prompt_sha256.empty() ? json() : json(v.prompt_sha256)},
          {"draft_status", v.draft_status},
          {"checks", std::move(checks)}};
}

json parse_content(const db::ItemVersion& v) {
  json j = json::parse(v.content_json, nullptr, false);
  if (!j.is_object())
    throw std::runtime_error("item " + v.item_id + " version " + std::to_string(v.version_no) +
                             ": stored content is not a JSON object");
  return j;
}

std::string text_field(const json& j, const char* key) {
  auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

json pair_json(double x, double y, int decimals) { return json::array({fixed(x, decimals), fixed(y, decimals)}); }

struct EvalFrame {
  FrameRecord frame;
  bool cp = false;
  std::vector<CdqaItem> cdqa;
};

// Whether `p` is `dir` or inside it, after resolving both (neither need exist).
bool lies_within(const fs::path& p, const fs::path& dir) {
  if (p.empty() || dir.empty()) return false;
  std::error_code e1, e2;
  const fs::path a = fs::weakly_canonical(p, e1), d = fs::weakly_canonical(dir, e2);
  if (e1 || e2 || a.empty() || d.empty()) return false;
  auto ai = a.begin();
  for (auto di = d.begin(); di != d.end(); ++di, ++ai) {
    if (di->empty()) continue;  // a trailing separator
    if (ai == a.end() || *ai != *di) return false;
  }
  return true;
}

std::string with_separator(std::string prefix) {
  if (!prefix.empty() && prefix.back() != '/') prefix += '/';
  return prefix;
}

class ReleaseWriter {
 public:
  ReleaseWriter(const ReleaseOptions& o, const fs::path& stage, ReleaseReport& rep)
      : o_(o), stage_(stage), rep_(rep), wdb_(o.work_db, db::Connection::ReadOnly{}) {}

  // The V2X-Seq-SPD tree the database was built from (never written to).
  fs::path spd_root() { return wdb_.meta("spd_root").value_or(""); }

  // A partial export (L1 only): the L1 folders from the database; every other file of
  // `old_release` (empty: none) was linked into the stage by the caller and is kept, with its
  // manifest entry (the same bytes). The manifest then lists exactly what is there and records
  // the partial export.
  void run_l1_only(const fs::path& old_release) {
    ReadSnapshot snapshot(wdb_.conn());
    meta_ = wdb_.all_meta();
    const L1ExportReport r = write_l1_files(wdb_, stage_);
    rep_.frames = r.frames;
    json m = {{"format", kReleaseFormat},
              {"provenance", {{"toolkit_version", kToolkitVersion},
                              {"built_with_toolkit_version", meta_value(meta_, "toolkit_version")},
                              {"reader", reader_provenance()}}}};
    std::map<std::string, json> kept;
    if (!old_release.empty() && fs::exists(old_release / "manifest.json")) {
      m = json::parse(read_file_bytes(old_release / "manifest.json"));
      for (const auto& e : m.value("files", json::array())) kept[e.value("path", "")] = e;
    }
    const std::string root = stage_.generic_string() + "/";
    for (const auto& e : fs::recursive_directory_iterator(stage_)) {
      if (!e.is_regular_file()) continue;
      const std::string rel = e.path().generic_string().substr(root.size());
      const auto k = kept.find(rel);
      const bool l1 = rel.rfind("l1_", 0) == 0;
      if (!l1 && k != kept.end() && k->second.value("size", int64_t{-1}) == static_cast<int64_t>(e.file_size()))
        hashed_[rel] = {k->second.value("sha256", ""), static_cast<int64_t>(e.file_size())};
      else
        hashed_[rel] = {sha256_file_hex(e.path()), static_cast<int64_t>(e.file_size())};
    }
    json files = json::array();
    for (const auto& [path, h] : hashed_) {
      files.push_back({{"path", path}, {"sha256", h.first}, {"size", h.second}});
      ++rep_.files;
      rep_.bytes += h.second;
    }
    m["files"] = std::move(files);
    json& partial = m["partial_exports"];
    if (!partial.is_array()) partial = json::array();
    partial.push_back({{"layers", {"L1"}},
                       {"frames", r.frames},
                       {"toolkit_version", kToolkitVersion},
                       {"rules_sha256", meta_value(meta_, "rules_sha256")},
                       {"templates_sha256", meta_value(meta_, "templates_sha256")},
                       {"reader", reader_provenance()}});
    const std::string text = m.dump(1) + "\n";
    put("manifest.json", text);
    ++rep_.files;
    rep_.bytes += static_cast<int64_t>(text.size());
  }

  void run() {
    ReadSnapshot snapshot(wdb_.conn());
    meta_ = wdb_.all_meta();
    const fs::path tdir = o_.templates_dir.empty() ? templates_dir() : o_.templates_dir;
    used_ = files_used(meta_, o_, tdir);
    rules_ = load_rules(used_[0].source);
    templates_ = load_templates(tdir);
    load_versions();

    write_l1_files(wdb_, stage_);
    // The public index builder fails on a missing L4 folder, so it exists even when empty.
    fs::create_directories(stage_ / kL4Dir);
    auto frames = wdb_.frames();
    std::sort(frames.begin(), frames.end(),
              [](const FrameRecord& a, const FrameRecord& b) { return a.sample_id < b.sample_id; });
    std::string cp_references;
    std::map<std::string, std::vector<std::string>> splits{{"train", {}}, {"val", {}}};
    for (const auto& f : frames) {
      const auto ctx = load_frame_context(wdb_, f);
      require_public_categories(*ctx);
      splits[f.split].push_back(f.sample_id);
      // A frame whose roadside frame is missing from the source has no image to give.
      if (f.roadside_present && !f.infra_image.empty())
        pool_.push_back({f.sample_id, f.split, f.sequence_id, image(f.infra_image)});
      if (rules_.views.enabled) view_frames_.emplace(f.sample_id, view_frame(*ctx));
      ++rep_.frames;
      const bool l2 = write_l2(*ctx);
      const bool l3 = write_l3(*ctx);
      if (ctx->is_cp_example()) {
        ++rep_.cp_examples;
        ++cp_per_split_[f.split];
        cp_references += write_cp_example(*ctx, l2, l3).dump() + "\n";
      }
      const bool in_eval = o_.eval_split == "all" || f.split == o_.eval_split;
      if (in_eval && (ctx->is_cp_example() || o_.cdqa_eval_all_frames))
        eval_.push_back({f, ctx->is_cp_example(), ctx->cdqa});
    }
    write_index();
    put(kCpReferences, cp_references);
    for (const auto& [split, ids] : splits) {
      std::string s;
      for (const auto& id : ids) s += id + "\n";
      put("splits/" + split + ".txt", s);
    }
    evaluate_remaining();
    write_eval();
    write_templates();
    write_validation();
    write_manifest();
    if (rep_.undrafted > 0)
      rep_.warnings.push_back(std::to_string(rep_.undrafted) +
                              " item(s) have no draft yet (run covlm build --stages drafts)");
  }

 private:
  std::string image(const std::string& dataset_relative) const {
    return dataset_relative.empty() ? std::string() : o_.dataset_prefix + dataset_relative;
  }
  json image_json(const std::string& dataset_relative) const {
    return dataset_relative.empty() ? json() : json(image(dataset_relative));
  }
  std::string release_path(const char* dir, const std::string& sample_id) const {
    return o_.release_prefix + dir + "/" + sample_id + ".json";
  }
  // Hashed from memory as written: reading 100+ MB back for the manifest would cost a second.
  void put(const std::string& rel, const std::string& text) {
    if (const std::string why = unsafe_release_path(rel); !why.empty())
      throw std::runtime_error(o_.work_db.string() + ": refusing to write " + why + " into the release");
    spd::write_text_file(stage_ / rel, text);
    hashed_[rel] = {sha256_hex(text), static_cast<int64_t>(text.size())};
  }

  // Files not written through put() (write_l1_files' folders) are hashed from disk; walking the
  // whole stage also guarantees the manifest lists every file that is there.
  void hash_unrecorded_files() {
    const std::string root = stage_.generic_string() + "/";
    for (const auto& e : fs::recursive_directory_iterator(stage_)) {
      if (!e.is_regular_file()) continue;
      const std::string full = e.path().generic_string();
      const std::string rel = full.compare(0, root.size(), root) == 0 ? full.substr(root.size()) : full;
      if (hashed_.count(rel)) continue;
      hashed_[rel] = {sha256_file_hex(e.path()), static_cast<int64_t>(e.file_size())};
    }
  }

  // What the reader said about the source tree at build time (meta keys written by run_build):
  // whether problems were allowed and which pairs were left out for them.
  json reader_provenance() const {
    const auto list = [&](const char* key) {
      const json j = json::parse(meta_value(meta_, key), nullptr, false);
      return j.is_array() ? j : json::array();
    };
    const std::string n = meta_value(meta_, "reader_problems");
    return {{"problems", n.empty() ? json() : json(std::stoll(n))},
            {"problems_allowed", meta_value(meta_, "reader_problems_allowed") == "true"},
            {"excluded_pairs", list("excluded_pairs")},
            {"problem_list", list("reader_problem_list")}};
  }

  json file_provenance() const {
    return {{"toolkit_version", kToolkitVersion},
            {"rules_version", rules_.version},
            {"rules_sha256", rules_.sha256},
            {"templates_version", templates_.templates_version},
            {"templates_sha256", templates_.templates_sha256}};
  }

  void load_versions() {
    for (const Layer l : kDraftedLayers) {
      const std::string layer(layer_name(l));
      auto& counts = status_counts_[layer];
      for (const char* s : kStatuses) counts[s] = 0;
      for (auto& v : db::current_versions(wdb_.conn(), layer)) {
        std::string id = v.item_id;
        versions_.emplace(std::move(id), Version{std::move(v), "", false, false});
      }
    }
    // Inside the snapshot, like the versions: the status and the text are of the same moment.
    if (o_.review_decisions)
      for (const auto& st : db::item_statuses(wdb_.conn()))
        if (auto it = versions_.find(st.item_id); it != versions_.end() && it->second.v.version_no == st.version_no)
          it->second.status = release_status(st.code);
  }

  // Statuses are asked for as the items are written (a decisions source may be slow or fail
  // part way), and once each.
  void evaluate(Version& e) {
    if (e.evaluated) return;
    if (!o_.review_decisions) e.status = status_of(o_, e.v);
    else if (e.status.empty()) e.status = "pending";
    e.included = e.status == "pass" || (o_.include_pending && e.status == "pending");
    e.evaluated = true;
    ++status_counts_[layer_of(e.v.item_id)][e.status];
    if (!e.included) ++rep_.skipped_by_status;
  }

  // Versions of items no frame visited still count in the manifest's status counts.
  void evaluate_remaining() {
    std::vector<std::string> ids;
    for (const auto& [id, e] : versions_)
      if (!e.evaluated) ids.push_back(id);
    std::sort(ids.begin(), ids.end());
    for (const auto& id : ids) evaluate(versions_.at(id));
  }

  // The included current version of an item, or nullptr (counting items that have none).
  const Version* included(const std::string& item_id) {
    auto it = versions_.find(item_id);
    if (it == versions_.end()) {
      ++rep_.undrafted;
      return nullptr;
    }
    evaluate(it->second);
    if (!it->second.included) return nullptr;
    exported_.push_back(&it->second);
    return &it->second;
  }

  // Categories come from builder/layers/categories.h at the evidence stage; a database built
  // before it holds lower-cased SPD classes, which the public encoder would read as unknown.
  void require_public_categories(const FrameContext& ctx) const {
    for (const auto& o : ctx.objects)
      if (!parse_category(o.category))
        throw std::runtime_error(o_.work_db.string() + ": object " + std::to_string(o.object_index) + " of " +
                                 ctx.frame.sample_id + " has category '" + o.category +
                                 "', outside the public vocabulary (builder/layers/categories.h): the evidence "
                                 "stage predates it; rerun covlm build --stages evidence and the stages after it");
  }

  json frame_header(const FrameRecord& f) const {
    return {{"sample_id", f.sample_id},
            {"split", f.split},
            {"token", f.vehicle_frame},
            {"scene_token", f.sequence_id},
            {"ego_image", image_json(f.ego_image)},
            {"infra_image", image_json(f.infra_image)}};
  }

  bool write_l2(const FrameContext& ctx) {
    const Version* v = included(db::item_id_for(ctx.frame.sample_id, "L2"));
    if (!v) return false;
    const json c = parse_content(v->v);
    json j = frame_header(ctx.frame);
    for (const char* k : {"ego_view", "roadside_view", "complementary_observations"}) j[k] = text_field(c, k);
    j["review_status"] = v->status;
    j["provenance"] = file_provenance();
    j["provenance"]["item"] = version_provenance(v->v);
    put(std::string(kL2Dir) + "/" + ctx.frame.sample_id + ".json", j.dump(1) + "\n");
    ++rep_.l2;
    ++rep_.l2_files;
    return true;
  }

  bool write_l3(const FrameContext& ctx) {
    json records = json::array();
    int drafted = 0;
    for (const CdqaItem& item : ctx.cdqa) {
      const std::string id = db::item_id_for(ctx.frame.sample_id, "L3", item.template_id);
      if (is_not_drafted(item)) {
        // rules-v2: no answer exists, so nothing was drafted or reviewed; JSON null throughout.
        records.push_back({{"item_id", id},
                               {"template_id", item.template_id},
                               {"question", item.question_released},
                               {"answer", json()},
                               {"reason", json()},
                               {"answer_source", item.answer_source},
                               {"use", item.use},
                               {"eligible", item.eligible},
                               {"exclusion_reason", item.exclusion_reason},
                               {"rule_fields", item.rule_fields},
                               {"draft_status", "not_drafted"},
                               {"review_status", json()},
                               {"provenance", json()}});
        continue;
      }
      const Version* v = included(id);
      if (!v) continue;
      const json c = parse_content(v->v);
      const std::string question = text_field(c, "question");
      records.push_back({{"item_id", id},
                         {"template_id", item.template_id},
                         {"question", question.empty() ? item.question_released : question},
                         {"answer", c.contains("answer") ? c["answer"] : json()},
                         {"reason", text_field(c, "reason")},
                         {"answer_source", item.answer_source},
                         {"use", item.use},
                         {"eligible", item.eligible},
                         {"exclusion_reason", item.exclusion_reason},
                         {"rule_fields", item.answer_source == "rule" ? item.rule_fields : json()},
                         {"draft_status", "drafted"},
                         {"review_status", v->status},
                         {"provenance", version_provenance(v->v)}});
      ++drafted;
    }
    // Beside included records only: a frame's file exists when a reviewed item is in it.
    if (drafted == 0) return false;
    json j = frame_header(ctx.frame);
    json catalog = json::array();
    // One decimal, as the evaluation bundles and the drafting prompts show the catalog.
    for (const auto& o : ctx.catalog)
      catalog.push_back({{"id", o.id},
                         {"token", o.token},
                         {"category", o.record->category},
                         {"distance_m", fixed(o.record->distance_m, 1)},
                         {"position", pair_json(o.record->x_lateral, o.record->y_forward, 1)}});
    j["catalog"] = std::move(catalog);
    rep_.l3 += drafted;
    j["records"] = std::move(records);
    j["provenance"] = file_provenance();
    put(std::string(kL3Dir) + "/" + ctx.frame.sample_id + ".json", j.dump(1) + "\n");
    ++rep_.l3_files;
    return true;
  }

  // The L4 file and the index row of a CP example when it is complete, and its CP reference
  // (cp_eval/references.jsonl: every CP example, whatever the review).
  json write_cp_example(const FrameContext& ctx, bool has_l2, bool has_l3) {
    const FrameRecord& f = ctx.frame;
    const PlanningTarget& plan = *ctx.plan;
    const auto critical = critical_objects(ctx, rules_.l4);
    json ids = json::array(), infra_ids = json::array(), table = json::array();
    for (const auto* o : critical) {
      const ObjectRecord& r = *o->record;
      ids.push_back(o->id);
      if (r.source == SourceView::InfraOnly) infra_ids.push_back(o->id);
      table.push_back({{"label", o->id},
                       {"id", o->id},
                       // The names the same object has elsewhere in the release: its neutral
                       // CDQA token and its cooperative label token (l1_perception `token`).
                       {"aliases", json::array({o->token, r.coop_token})},
                       {"category", r.category},
                       {"visibility_source", std::string(public_visibility_source(r.source))},
                       {"object_index", r.object_index},
                       {"distance_m", fixed(r.distance_m)},
                       {"position", pair_json(r.x_lateral, r.y_forward, 3)},
                       {"position_bin", r.position_bin},
                       {"instant_speed_mps", fixed(r.speed_mps)},
                       {"smoothed_speed_mps", fixed(r.smoothed_speed_mps)},
                       {"motion_state_refined", std::string(motion_state_name(r.motion))},
                       {"heading_refined", std::string(relative_heading_name(r.heading))}});
    }
    json waypoints = json::array();
    for (const auto& w : plan.waypoints) waypoints.push_back(pair_json(w.x(), w.y(), 3));
    const std::string command(command_name(plan.command));
    const json l3_path = has_l3 ? json(release_path(kL3Dir, f.sample_id)) : json();

    const json reference = {{"sample_id", f.sample_id}, {"token", f.vehicle_frame},  {"split", f.split},
                            {"scene_token", f.sequence_id}, {"command", command},       {"waypoints", waypoints},
                            {"horizon_sec", 3.0}};
    const Version* v = included(db::item_id_for(f.sample_id, "L4"));
    if (!v) {
      leave_out(f.sample_id, left_out_reason(db::item_id_for(f.sample_id, "L4")));
      return reference;
    }
    const json c = parse_content(v->v);
    json j = frame_header(f);
    j["gt_action"] = {{"command", command},
                      {"command_id", static_cast<int>(plan.command)},
                      {"waypoints", waypoints},
                      {"horizon_sec", 3.0},
                      {"natural_language", "The ego vehicle " + command_phrase(plan.command) + " (" + command +
                                               ") over the next 3.0 s."}};
    j["l4_cot"] = {{"scene_overview", text_field(c, "scene_overview")},
                   {"critical_objects_v2x", text_field(c, "critical_objects_v2x")},
                   {"decision_reasoning", text_field(c, "decision_reasoning")}};
    j["critical_object_ids"] = ids;
    j["infra_only_critical_ids"] = infra_ids;
    j["input_bundle"] = {{"l3_path", l3_path},
                         {"l2_path", has_l2 ? json(release_path(kL2Dir, f.sample_id)) : json()}};
    j["trajectory_grounded_infra_role"] = text_field(c, "trajectory_grounded_infra_role");
    j["critical_object_table"] = std::move(table);
    j["review_status"] = v->status;
    j["provenance"] = file_provenance();
    j["provenance"]["item"] = version_provenance(v->v);

    // The L4 folder holds exactly the examples the public builder turns into index rows, and
    // each row's target_text passes the public three-part parser; anything else stays out of
    // both, counted with its reason.
    PublicIndexRow row = public_index_row(f.sample_id, j, o_.release_prefix + kL4Dir);
    std::string reason;
    if (!row.missing.empty()) {
      reason = "no " + row.missing.front();
    } else if (const auto problems = three_part_problems(row.row["target_text"].get<std::string>());
               !problems.empty()) {
      reason = "target_text rejected by the three-part parser: " + problems.front();
    }
    if (!reason.empty()) {
      unexport(v);
      leave_out(f.sample_id, reason);
      return reference;
    }
    put(std::string(kL4Dir) + "/" + f.sample_id + ".json", j.dump(1) + "\n");
    ++rep_.l4;
    // The side file says who drafted each row's text: the rows themselves stay the builder's.
    json side = version_provenance(v->v);
    side["sample_id"] = f.sample_id;
    side["review_status"] = v->status;
    side["l4_item_id"] = v->v.item_id;
    index_rows_[f.sample_id + ".json"] = {python_json_dumps(row.row) + "\n", side.dump() + "\n"};
    return reference;
  }

  // Rows in the builder's order: sorted L4 file names.
  void write_index() {
    std::string index, side;
    for (const auto& [file, texts] : index_rows_) {
      index += texts.first;
      side += texts.second;
    }
    put("index.jsonl", index);
    put(kIndexProvenance, side);
    rep_.index_rows = static_cast<int>(index_rows_.size());
    for (const auto& [reason, n] : left_out_) rep_.left_out += n;
  }

  void leave_out(const std::string& sample_id, const std::string& reason) {
    ++left_out_[reason];
    left_out_samples_.push_back({{"sample_id", sample_id}, {"reason", reason}});
  }

  // Why an L4 item is not in the release (called after included() said so).
  std::string left_out_reason(const std::string& item_id) const {
    const auto it = versions_.find(item_id);
    if (it == versions_.end()) return "not drafted";
    return "review status " + it->second.status;
  }

  // An included version that is not written after all does not count as exported.
  void unexport(const Version* v) {
    exported_.erase(std::remove(exported_.begin(), exported_.end(), v), exported_.end());
  }

  static ViewFrame view_frame(const FrameContext& ctx) {
    const FrameRecord& f = ctx.frame;
    ViewFrame v{f.sample_id, f.vehicle_frame, f.infra_frame, f.ego_image,
                f.roadside_present ? f.infra_image : std::string(), view_objects(ctx)};
    return v;
  }

  // The annotated views of the evaluation frames and of their shuffled donors.
  RenderedViews write_views(const std::unordered_map<std::string, const ControlAssignment*>& donor) {
    std::map<std::string, ViewRequest> req;  // by sample id: a donor that is evaluated is drawn once
    for (const auto& e : eval_) {
      auto& r = req[e.frame.sample_id];
      r.frame = &view_frames_.at(e.frame.sample_id);
      r.ego = r.roadside = true;
    }
    for (const auto& [recipient, a] : donor) {
      auto& r = req[a->donor_sample_id];
      r.frame = &view_frames_.at(a->donor_sample_id);
      r.roadside = true;
    }
    std::vector<ViewRequest> list;
    for (const auto& [id, r] : req) list.push_back(r);
    const fs::path root = spd_root();
    if (root.empty())
      throw std::runtime_error(o_.work_db.string() + ": no spd_root recorded; the annotated views need the source tree");
    RenderedViews v = render_views(root, list, rules_.views, o_.threads,
                                   [&](const std::string& rel, const std::string& bytes) { put(rel, bytes); });
    rep_.view_images = v.files;
    rep_.images_decoded = v.images_decoded;
    rep_.view_seconds = v.seconds;
    // The drawing's own record, and what it says about the labels: none may cover another.
    for (const auto& [path, rec] : v.drawn) {
      std::vector<placement::Rect> labels;
      for (const auto& l : rec["labels"]) {
        ++rep_.view_labels;
        if (l["label"].is_null()) {
          ++rep_.view_labels_unplaced;
          continue;
        }
        const auto& r = l["label"];
        const float x = r[0].get<float>(), y = r[1].get<float>();
        labels.push_back({x, y, x + r[2].get<float>(), y + r[3].get<float>()});
        rep_.view_leader_lines += l["leader"].get<bool>() ? 1 : 0;
      }
      rep_.view_label_overlaps += placement::count_overlapping_pairs(labels);
      views_jsonl_ += rec.dump() + "\n";
    }
    put("cdqa_eval/views.jsonl", views_jsonl_);
    return v;
  }

  // The decoding settings every evaluation prompt carries (rules-v2 "Evaluation decoding").
  json decoding(int64_t pixel_budget) const {
    return {{"temperature", rules_.decoding.temperature},
            {"repetition_penalty", rules_.decoding.repetition_penalty},
            {"max_new_tokens", rules_.decoding.max_new_tokens},
            {"image_pixel_budget", pixel_budget}};
  }

  // The roadside image and the list of images a condition's prompt shows, as the model gets
  // them: annotated views, the blank, or the donor's annotated roadside view.
  void annotate_row(json& b, const FrameRecord& f, const ControlAssignment* a, const RenderedViews& v) const {
    const std::string rp = o_.release_prefix;
    const std::string ego = rp + v.ego.at(f.sample_id);
    b["ego_image"] = ego;
    b["ego_source_image"] = image_json(f.ego_image);
    json images = json::array({ego});
    json& road = b["roadside_image"];
    const Condition c = parse_condition_or_throw(b.value("condition", ""), f.sample_id + " bundle");
    const auto own = v.roadside.find(f.sample_id);
    switch (c) {
      case Condition::Valid:
        if (own != v.roadside.end()) {
          road = {{"kind", "paired"}, {"path", rp + own->second}, {"source_image", image_json(f.infra_image)}};
          images.push_back(rp + own->second);
        } else {
          road = {{"kind", "missing"}, {"path", json()}};  // the pair's roadside frame is not in the source
        }
        break;
      case Condition::EgoOnly: road = {{"kind", "none"}}; break;
      case Condition::Blank:
        road = {{"kind", "blank"}, {"path", rp + v.blank.at(f.sample_id)}};
        images.push_back(rp + v.blank.at(f.sample_id));
        break;
      case Condition::Shuffled:
        road = {{"kind", "shuffled"},
                {"path", rp + v.roadside.at(a->donor_sample_id)},
                {"donor_sample_id", a->donor_sample_id},
                {"source_image", a->donor_infra_image}};
        images.push_back(rp + v.roadside.at(a->donor_sample_id));
        break;
    }
    b["images"] = std::move(images);
    b["decoding"] = decoding(rules_.decoding.cdqa_image_pixel_budget);
  }

  void write_eval() {
    std::vector<ControlFrame> recipients;
    for (const auto& e : eval_)
      recipients.push_back({e.frame.sample_id, e.frame.split, e.frame.sequence_id, image(e.frame.infra_image)});
    const ShuffledControls controls = assign_shuffled_controls(recipients, pool_, o_.control_seed);
    for (const auto& s : controls.splits)
      if (!s.assigned) rep_.warnings.push_back("no shuffled controls: " + s.reason);
    std::unordered_map<std::string, const ControlAssignment*> donor;
    for (const auto& a : controls.assignments) donor[a.sample_id] = &a;
    for (const auto& e : eval_) rep_.controls += donor.count(e.frame.sample_id) ? 1 : 0;
    rep_.eval_frames = static_cast<int>(eval_.size());
    put("controls/shuffled.json", shuffled_controls_json(controls).dump(1) + "\n");

    const bool views = rules_.views.enabled;
    const RenderedViews rendered = views ? write_views(donor) : RenderedViews{};
    std::string prompts, references, cp_prompts;
    for (const auto& e : eval_) {
      const FrameRecord& f = e.frame;
      const auto d = donor.find(f.sample_id);
      const ControlAssignment* a = d == donor.end() ? nullptr : d->second;
      for (auto& [condition, bundle] : wdb_.bundles(f.sample_id)) {
        json b = std::move(bundle);
        b["split"] = f.split;
        b["image_pixel_budget"] = views ? rules_.decoding.cdqa_image_pixel_budget : kCdqaImagePixelBudget;
        const Condition c = parse_condition_or_throw(condition, o_.work_db.string() + ": eval bundle of " + f.sample_id);
        if (c == Condition::Shuffled && !a) continue;  // no controls: said in the warnings and shuffled.json
        if (views) {
          annotate_row(b, f, a, rendered);
        } else {  // rules-v1: the raw camera images
          if (auto it = b.find("ego_image"); it != b.end() && it->is_string()) *it = image(it->get<std::string>());
          json& road = b["roadside_image"];
          if (c == Condition::Shuffled)
            road = {{"kind", "shuffled"}, {"path", a->donor_infra_image}, {"donor_sample_id", a->donor_sample_id}};
          else if (auto p = road.find("path"); p != road.end() && p->is_string())
            *p = image(p->get<std::string>());
        }
        prompts += b.dump() + "\n";
      }
      for (const EvalTask& t : templates_.tasks) {
        const auto item = std::find_if(e.cdqa.begin(), e.cdqa.end(),
                                       [&](const CdqaItem& i) { return i.template_id == t.template_id; });
        if (item == e.cdqa.end())
          throw std::runtime_error(f.sample_id + ": no CDQA item for template " + t.template_id + " (task " + t.id +
                                   "): rerun covlm build --stages cdqa");
        json r = {{"sample_id", f.sample_id},
                  {"split", f.split},
                  {"task", t.id},
                  {"kind", t.kind},
                  {"template_id", t.template_id},
                  {"answer", item->rule_answer},
                  {"eligible", item->eligible},
                  {"exclusion_reason", item->exclusion_reason}};
        if (!t.options.empty()) r["options"] = t.options;
        references += r.dump() + "\n";
      }
      if (e.cp)
        cp_prompts += json{{"sample_id", f.sample_id},
                           {"split", f.split},
                           {"token", f.vehicle_frame},
                           {"ego_image", image_json(f.ego_image)},
                           {"infra_image", image_json(f.infra_image)},
                           {"shuffled_infra_image", a ? json(a->donor_infra_image) : json()},
                           {"prompt", kCpPrompt},
                           {"prompt_version", kCpPromptVersion},
                           {"image_pixel_budget", views ? rules_.decoding.cp_image_pixel_budget : kCpImagePixelBudget},
                           {"max_new_tokens", views ? rules_.decoding.max_new_tokens : kCpMaxNewTokens},
                           {"decoding", views ? decoding(rules_.decoding.cp_image_pixel_budget) : json()}}
                          .dump() +
                      "\n";
    }
    put("cdqa_eval/prompts.jsonl", prompts);
    put("cdqa_eval/references.jsonl", references);
    write_validity(prompts, references);
    put("cp_eval/prompts.jsonl", cp_prompts);
  }

  // stats/cdqa_validity.json: what text-only strategies score on this release's own prompts and
  // references, with its own scorer (eval/cdqa_baselines.h).
  void write_validity(const std::string& prompts, const std::string& references) {
    json j;
    try {
      j = eval::to_json(eval::text_only_baselines(prompts, references, views_jsonl_));
    } catch (const eval::InputError& e) {  // no eligible reference: nothing to score
      j = {{"passed", json()}, {"not_scored", e.what()}};
    }
    validity_summary_ = {{"file", "stats/cdqa_validity.json"},
                         {"max_roadside_task_pct", j.value("max_roadside_task_pct", json())},
                         {"max_overall_gain_absent_pp", j.value("max_overall_gain_absent_pp", json())},
                         {"passed", j.value("passed", json())}};
    put("stats/cdqa_validity.json", j.dump(1) + "\n");
  }

  void write_templates() {
    for (const auto& u : used_) put("templates/" + u.copy_name, read_file_bytes(u.source));
    put(std::string("templates/") + kCpPromptVersion + ".txt", std::string(kCpPrompt) + "\n");
  }

  void write_validation() {
    std::map<std::string, std::pair<int, int>> checks;  // name -> passed, checked
    for (const char* c : kFiveChecks) checks[c] = {0, 0};
    std::pair<int, int> rule_answer{0, 0};
    std::map<std::string, std::map<std::string, int>> inspected;
    std::map<std::string, std::map<std::string, int>> drafters;  // layer -> drafter -> texts
    for (const Layer layer : kDraftedLayers) {
      const std::string l(layer_name(layer));
      for (const char* s : {"pass", "pending"}) inspected[l][s] = 0;
      drafters[l] = {};
    }
    // Items that went out passed although a check fails: only with a reviewer's recorded
    // override, counted here so the release says how many.
    std::map<std::string, int> overridden;
    for (const Layer l : kDraftedLayers) overridden[std::string(layer_name(l))] = 0;
    json overridden_items = json::array();
    for (const Version* v : exported_) {
      ++inspected[layer_of(v->v.item_id)][v->status];
      ++drafters[layer_of(v->v.item_id)][v->v.drafter];
      if (v->status == "pass" && v->v.draft_status != "passed") {
        ++overridden[layer_of(v->v.item_id)];
        overridden_items.push_back(v->v.item_id);
      }
      for (const auto& c : v->v.checks) {
        auto* slot = c.check == drafts::kRuleAnswerCheck ? &rule_answer : nullptr;
        if (auto it = checks.find(c.check); it != checks.end()) slot = &it->second;
        if (!slot) continue;
        slot->first += c.passed ? 1 : 0;
        ++slot->second;
      }
    }
    json jc = json::object();
    for (const auto& [name, pc] : checks) jc[name] = {{"passed", pc.first}, {"checked", pc.second}};
    const double per_frame = rep_.frames ? static_cast<double>(rep_.l3) / rep_.frames : 0.0;
    const json j = {{"scene_descriptions", {{"exported", rep_.l2}, {"frames", rep_.frames}, {"drafters", drafters["L2"]}}},
                    {"cdqa_annotations",
                     {{"exported", rep_.l3},
                      {"frames", rep_.frames},
                      {"per_frame", fixed(per_frame, 3)},
                      {"templates", static_cast<int>(templates_.templates.size())},
                      {"drafters", drafters["L3"]}}},
                    {"rationales",
                     {{"exported", rep_.l4},
                      {"cp_examples", rep_.cp_examples},
                      {"drafters", drafters["L4"]},
                      {"index_rows", rep_.index_rows},
                      {"left_out_of_index", rep_.left_out},
                      {"left_out_by_reason", left_out_}}},
                    {"cp_examples", {{"train", cp_per_split_["train"]}, {"val", cp_per_split_["val"]}}},
                    {"consistency_checks", std::move(jc)},
                    {"rule_answer_check", {{"passed", rule_answer.first}, {"checked", rule_answer.second}}},
                    {"manual_inspection", inspected},
                    {"cdqa_text_only_baselines", validity_summary_},
                    {"annotated_views",
                     {{"file", rules_.views.enabled ? json("cdqa_eval/views.jsonl") : json()},
                      {"images", rep_.view_images},
                      {"labels", rep_.view_labels},
                      {"overlapping_label_pairs", rep_.view_label_overlaps},
                      {"labels_without_place", rep_.view_labels_unplaced},
                      {"leader_lines", rep_.view_leader_lines}}},
                    {"check_overrides", {{"by_layer", overridden}, {"items", overridden_items}}},
                    {"include_pending", o_.include_pending}};
    put("stats/validation.json", j.dump(1) + "\n");
    // The evidence-statistics figure (paper, Appendix A "Object-source distribution").
    const auto st = db::rule_layer_stats(wdb_);
    EvidenceCounts ec;
    for (const auto& [cls, m] : st["objects"]["by_class_and_source"].items())
      for (const auto& [src, n] : m.items()) ec.by_class[cls][src] = n.get<long long>();
    json hist = json::object();
    for (const auto& [k, n] : st["roadside_only_per_frame"]["histogram"].items()) {
      ec.roadside_only_per_frame[std::stoi(k)] = n.get<long long>();
      hist[k] = n;
    }
    put("stats/evidence_statistics.png", evidence_figure_png(ec));
    put("stats/evidence_statistics.json",
        json{{"by_class_and_source", json::parse(st["objects"]["by_class_and_source"].dump())},
             {"roadside_only_per_frame", hist},
             {"frames_with_roadside_only", st["roadside_only_per_frame"]["frames_with_any"].get<long long>()}}
                .dump(1) + "\n");
  }

  static std::string layer_of(const std::string& item_id) {
    const auto id = parse_item_id(item_id);
    return id ? std::string(layer_name(id->layer)) : "other";
  }

  void write_manifest() {
    hash_unrecorded_files();
    json files = json::array();
    for (const auto& [path, h] : hashed_) {
      files.push_back({{"path", path}, {"sha256", h.first}, {"size", h.second}});
      ++rep_.files;
      rep_.bytes += h.second;
    }
    std::set<std::string> drafters, models, server_models;
    for (const Version* v : exported_) {
      drafters.insert(v->v.drafter);
      models.insert(v->v.model);
      if (!v->v.server_model.empty()) server_models.insert(v->v.server_model);
    }
    json used = json::object();
    for (const auto& u : used_)
      used[u.role] = {{"version", u.version.empty() ? json() : json(u.version)},
                      {"sha256", u.sha256},
                      {"file", "templates/" + u.copy_name}};
    used["cp_prompt"] = {{"version", kCpPromptVersion},
                         {"sha256", sha256_hex(std::string(kCpPrompt) + "\n")},
                         {"file", std::string("templates/") + kCpPromptVersion + ".txt"}};
    json exported = json::object();
    for (const Layer l : kDraftedLayers) exported[std::string(layer_name(l))] = 0;
    for (const Version* v : exported_) {
      json& n = exported[layer_of(v->v.item_id)];
      n = n.is_number() ? n.get<int>() + 1 : 1;
    }
    const json m = {{"format", kReleaseFormat},
                    {"files", std::move(files)},
                    {"provenance",
                     {{"toolkit_version", kToolkitVersion},
                      {"built_with_toolkit_version", meta_value(meta_, "toolkit_version")},
                      {"files_used", std::move(used)},
                      {"drafters", drafters},
                      {"models", models},
                      {"server_models", server_models},
                      {"reader", reader_provenance()},
                      {"work_db_drafter", meta_value(meta_, "drafter")},
                      {"work_db_draft_model", meta_value(meta_, "draft_model")}}},
                    {"review",
                     {{"include_pending", o_.include_pending},
                      {"status_source", o_.review_decisions || o_.review_status ? "review decisions"
                                                                                : "none (every item pending)"},
                      {"status_counts", status_counts_},
                      {"exported", std::move(exported)},
                      {"skipped_by_status", rep_.skipped_by_status},
                      {"undrafted", rep_.undrafted}}},
                    {"index",
                     {{"file", "index.jsonl"},
                      {"provenance_file", kIndexProvenance},
                      {"public_builder",
                       std::string("projects/covla_baseline/data/build_index.py --l4-dir ") + o_.release_prefix +
                           kL4Dir + " --target-parts 3"},
                      {"rows", rep_.index_rows},
                      {"cp_examples", rep_.cp_examples},
                      {"left_out", rep_.left_out},
                      {"left_out_by_reason", left_out_},
                      {"left_out_samples", left_out_samples_}}},
                    {"options",
                     {{"dataset_prefix", o_.dataset_prefix},
                      {"release_prefix", o_.release_prefix},
                      {"control_seed", o_.control_seed},
                      {"eval_split", o_.eval_split},
                      {"cdqa_eval_all_frames", o_.cdqa_eval_all_frames}}},
                    {"counts",
                     {{"frames", rep_.frames},
                      {"cp_examples", rep_.cp_examples},
                      {"l2", rep_.l2},
                      {"l3", rep_.l3},
                      {"l4", rep_.l4},
                      {"eval_frames", rep_.eval_frames},
                      {"shuffled_controls", rep_.controls}}}};
    const std::string text = m.dump(1) + "\n";
    put("manifest.json", text);
    ++rep_.files;
    rep_.bytes += static_cast<int64_t>(text.size());
  }

  const ReleaseOptions& o_;
  fs::path stage_;
  ReleaseReport& rep_;
  db::WorkDb wdb_;
  std::map<std::string, std::string> meta_;
  std::vector<UsedFile> used_;
  Rules rules_;
  TemplateSet templates_;
  std::unordered_map<std::string, Version> versions_;
  std::map<std::string, std::map<std::string, int>> status_counts_;
  std::vector<const Version*> exported_;
  std::vector<EvalFrame> eval_;
  std::vector<ControlFrame> pool_;
  std::map<std::string, ViewFrame> view_frames_;
  json validity_summary_;
  std::string views_jsonl_;  // cdqa_eval/views.jsonl  // every key frame: donors come from whole splits
  std::map<std::string, std::pair<std::string, int64_t>>
      hashed_;  // release path -> sha256, size  // every key frame: the shuffled controls cover whole splits
  std::map<std::string, int> cp_per_split_;
  // L4 file name -> (index row, index_provenance row); a map keeps the builder's sorted order.
  std::map<std::string, std::pair<std::string, std::string>> index_rows_;
  std::map<std::string, int> left_out_;  // reason -> CP examples
  json left_out_samples_ = json::array();
};

}  // namespace

ReleaseReport write_release(const ReleaseOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  ReleaseOptions o = options;
  o.dataset_prefix = with_separator(o.dataset_prefix);
  o.release_prefix = with_separator(o.release_prefix);
  if (o.eval_split != "val" && o.eval_split != "train" && o.eval_split != "all")
    throw std::runtime_error("eval split '" + o.eval_split + "': expected val, train or all");
  const bool l1_only = !o.layers.empty();
  if (l1_only && o.layers != std::vector<std::string>{"L1"})
    throw std::runtime_error("layers: only L1 can be exported alone (or every layer, with none named)");
  if (!fs::is_regular_file(o.work_db))
    throw std::runtime_error(o.work_db.string() + ": no work database (run covlm build first)");
  const fs::path out = release_folder(o.out);
  if (lies_within(o.work_db, out))
    throw std::runtime_error(out.string() + ": holds the work database; write the release elsewhere");
  ReleaseReport rep;
  ReleaseWriter writer(o, staging_folder(out), rep);
  if (const fs::path spd = writer.spd_root(); lies_within(out, spd) || lies_within(spd, out))
    throw std::runtime_error(out.string() + ": inside or around the source tree " + spd.string() +
                             ", which is never written to");
  const ReleaseTarget target = prepare_release_target(out, o.force);
  try {
    fs::remove_all(target.stage);
    fs::create_directories(target.stage);
    if (l1_only) {
      if (target.exists) link_release_files(out, target.stage, {"l1_perception", "l1_motion_refined", "manifest.json"});
      writer.run_l1_only(target.exists ? out : fs::path());
    } else {
      writer.run();
    }
    install_release(target);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(target.stage, ec);
    throw;
  }
  rep.out = out;
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace covlm::exports
