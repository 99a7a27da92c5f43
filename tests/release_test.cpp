// The release writer (exports/release.h) on a generated tree built through the drafts and
// checks stages with the offline drafter: determinism, review gating, the public L4 fields, the
// shuffled controls, the manifest, and failures that must leave nothing behind.
#include "exports/release.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>

#include "builder/build.h"
#include "builder/layers/categories.h"
#include "builder/util/sha256.h"
#include "db/drafts_db.h"
#include "db/work_db.h"
#include "exports/public_index.h"
#include "exports/release_controls.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using exports::ReleaseOptions;
using exports::ReleaseReport;
using exports::write_release;
using nlohmann::json;

// The shared release tree (tests/fixtures.h): no CP example has a roadside-only critical object.
synth::SynthOptions tree_options() { return testing::release_tree_options(); }

fs::path spd_root() { return testing::generated_tree("release", tree_options()) / "V2X-Seq-SPD"; }

// Built once; tests only read it.
const fs::path& work_db() {
  static const fs::path built = [] {
    const fs::path p = testing::temp_dir("release-db") / "work.db";
    BuildOptions b;
    b.spd_root = spd_root();
    b.work_db = p;
    b.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
    b.drafts.drafter = "offline";
    b.drafts.log = nullptr;
    b.log = nullptr;
    run_build(b);
    return p;
  }();
  return built;
}

ReleaseOptions options(const std::string& name) {
  ReleaseOptions o;
  o.work_db = work_db();
  o.out = testing::temp_dir("release-" + name) / "release";
  return o;
}

ReleaseOptions everything_passes(const std::string& name) {
  ReleaseOptions o = options(name);
  o.review_status = [](const db::ItemVersion&) { return std::string("pass"); };
  return o;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

json read_json(const fs::path& p) { return json::parse(slurp(p)); }

std::vector<json> read_jsonl(const fs::path& p) {
  std::vector<json> rows;
  std::istringstream in(slurp(p));
  for (std::string line; std::getline(in, line);) rows.push_back(json::parse(line));
  return rows;
}

// Release-relative path -> bytes.
std::map<std::string, std::string> tree_bytes(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) out[fs::relative(e.path(), root).generic_string()] = slurp(e.path());
  return out;
}

// Entries beside `out` other than `out` itself: a staging folder left behind would show here.
std::vector<std::string> leftovers(const fs::path& out) {
  std::vector<std::string> v;
  for (const auto& e : fs::directory_iterator(out.parent_path()))
    if (e.path().filename() != out.filename()) v.push_back(e.path().filename().string());
  return v;
}

struct DbFacts {
  std::vector<FrameRecord> frames;
  std::map<std::string, FrameRecord> by_id;
  int cp = 0;
  int versions = 0;
  int l3_items = 0;  // rules-v2: 16 per frame less the rule answers that do not exist (not drafted)
};

const DbFacts& facts() {
  static const DbFacts f = [] {
    DbFacts d;
    db::WorkDb w(work_db());
    d.frames = w.frames();
    for (const auto& fr : d.frames) {
      d.by_id[fr.sample_id] = fr;
      auto plan = w.plan(fr.sample_id);
      if (fr.complete_horizon && plan && plan->complete) ++d.cp;
      for (const auto& i : w.cdqa_items(fr.sample_id)) d.l3_items += is_not_drafted(i) ? 0 : 1;
    }
    d.versions = static_cast<int>(db::current_versions(w.conn()).size());
    return d;
  }();
  return f;
}

std::string first_val_cp_example(const fs::path& release) {
  for (const auto& row : read_jsonl(release / "index.jsonl"))
    if (row["split"] == "val") return row["sample_id"];
  return "";
}

TEST(Release, TwoExportsOfTheSameDatabaseAreByteIdentical) {
  ReleaseOptions a = everything_passes("twice-a"), b = everything_passes("twice-b");
  const ReleaseReport ra = write_release(a);
  const ReleaseReport rb = write_release(b);
  const auto ta = tree_bytes(a.out), tb = tree_bytes(b.out);
  ASSERT_EQ(ta.size(), tb.size());
  EXPECT_EQ(static_cast<size_t>(ra.files), ta.size());
  for (const auto& [path, bytes] : ta) {
    auto it = tb.find(path);
    ASSERT_NE(it, tb.end()) << path;
    EXPECT_TRUE(bytes == it->second) << path << " differs between two exports";
  }
  // Nothing of this machine in the content: no absolute path, neither temp folder.
  for (const auto& [path, bytes] : ta) {
    EXPECT_EQ(bytes.find(a.out.parent_path().string()), std::string::npos) << path;
    EXPECT_EQ(bytes.find(work_db().parent_path().string()), std::string::npos) << path;
    EXPECT_EQ(bytes.find(spd_root().string()), std::string::npos) << path;
  }
  EXPECT_EQ(ra.frames, static_cast<int>(facts().frames.size()));
  EXPECT_EQ(ra.cp_examples, facts().cp);
  EXPECT_EQ(ra.l2, ra.frames);
  EXPECT_EQ(ra.l3, facts().l3_items);
  EXPECT_EQ(ra.l4, ra.cp_examples);
  EXPECT_EQ(ra.skipped_by_status, 0);
  EXPECT_EQ(ra.undrafted, 0);

  // The replaced release is the new one and the old folder is gone.
  a.force = true;
  write_release(a);
  EXPECT_EQ(tree_bytes(a.out), ta);
  EXPECT_TRUE(leftovers(a.out).empty());
}

TEST(Release, WithEveryItemPendingOnlyTheRuleComputedFilesAreWritten) {
  const ReleaseOptions o = options("pending");  // default status: every version pending
  const ReleaseReport r = write_release(o);
  EXPECT_EQ(r.l2 + r.l3 + r.l4, 0);
  EXPECT_EQ(r.skipped_by_status, facts().versions);
  for (const char* d : {"l2_scene_v1", "l3_vlm_qa_v1"}) EXPECT_FALSE(fs::exists(o.out / d)) << d;
  for (const char* f : {"index.jsonl", "index_provenance.jsonl", "splits/train.txt", "splits/val.txt",
                        "cdqa_eval/prompts.jsonl", "cdqa_eval/references.jsonl", "cp_eval/prompts.jsonl",
                        "cp_eval/references.jsonl", "controls/shuffled.json", "stats/validation.json",
                        "manifest.json", "templates/rules-v3.json"})
    EXPECT_TRUE(fs::is_regular_file(o.out / f)) << f;
  EXPECT_EQ(std::distance(fs::directory_iterator(o.out / "l1_perception"), fs::directory_iterator()), r.frames);

  // The public builder needs the L4 folder (it raises without one): there, and empty, and the
  // index has no row rather than rows without a target. The manifest and the validation table
  // say how many were left out and why.
  EXPECT_TRUE(fs::is_directory(o.out / "l4_cot_v1"));
  EXPECT_TRUE(fs::is_empty(o.out / "l4_cot_v1"));
  EXPECT_EQ(slurp(o.out / "index.jsonl"), "");
  EXPECT_EQ(slurp(o.out / "index_provenance.jsonl"), "");
  EXPECT_EQ(r.index_rows, 0);
  EXPECT_EQ(r.left_out, facts().cp);
  const json why = {{"review status pending", facts().cp}};
  const json mi = read_json(o.out / "manifest.json")["index"];
  EXPECT_EQ(mi["rows"], 0);
  EXPECT_EQ(mi["cp_examples"], facts().cp);
  EXPECT_EQ(mi["left_out"], facts().cp);
  EXPECT_EQ(mi["left_out_by_reason"], why);
  EXPECT_EQ(mi["left_out_samples"].size(), static_cast<size_t>(facts().cp));
  const json vr = read_json(o.out / "stats/validation.json")["rationales"];
  EXPECT_EQ(vr["index_rows"], 0);
  EXPECT_EQ(vr["left_out_of_index"], facts().cp);
  EXPECT_EQ(vr["left_out_by_reason"], why);
  EXPECT_EQ(vr["drafters"], json::object());
  // CP references (rule-computed) cover every CP example whatever the review.
  const auto cp_refs = read_jsonl(o.out / "cp_eval/references.jsonl");
  EXPECT_EQ(static_cast<int>(cp_refs.size()), facts().cp);
  for (const auto& row : cp_refs) {
    EXPECT_EQ(row["waypoints"].size(), 6u);
    EXPECT_FALSE(row.contains("target_text"));
  }
  // References come from the rule answers, whatever the review says.
  EXPECT_EQ(read_jsonl(o.out / "cdqa_eval/references.jsonl").size(), static_cast<size_t>(7 * r.eval_frames));

  const json m = read_json(o.out / "manifest.json");
  EXPECT_EQ(m["review"]["include_pending"], false);
  EXPECT_EQ(m["review"]["status_counts"]["L3"]["pending"], facts().l3_items);
  EXPECT_EQ(m["review"]["exported"]["L3"], 0);

  // include_pending takes them all, marked.
  ReleaseOptions p = options("pending-included");
  p.include_pending = true;
  const ReleaseReport rp = write_release(p);
  EXPECT_EQ(rp.l3, facts().l3_items);
  const std::string sid = first_val_cp_example(p.out);
  EXPECT_EQ(read_json(p.out / "l4_cot_v1" / (sid + ".json"))["review_status"], "pending");
  EXPECT_EQ(rp.index_rows, facts().cp);
  for (const auto& side : read_jsonl(p.out / "index_provenance.jsonl")) {
    EXPECT_EQ(side["review_status"], "pending");
    EXPECT_EQ(side["drafter"], "offline");
  }
  const json l3 = read_json(p.out / "l3_vlm_qa_v1" / (sid + ".json"));  // held: a temporary's member would dangle
  EXPECT_EQ(l3["records"].size(), 16u);
  for (const auto& rec : l3["records"]) {
    // A record whose rule answer does not exist is never drafted nor reviewed.
    if (rec.value("draft_status", "") == "not_drafted") EXPECT_TRUE(rec["answer"].is_null());
    else EXPECT_EQ(rec["review_status"], "pending");
  }
}

TEST(Release, AReviewersRejectRemovesExactlyThatRecord) {
  const ReleaseOptions all = everything_passes("reject-base");
  write_release(all);
  const std::string sid = first_val_cp_example(all.out);
  ASSERT_FALSE(sid.empty());
  const std::string rejected = db::item_id_for(sid, "L3", "relative_distance_2");

  ReleaseOptions one = options("reject-one");
  one.review_status = [&](const db::ItemVersion& v) { return std::string(v.item_id == rejected ? "reject" : "pass"); };
  const ReleaseReport r = write_release(one);
  EXPECT_EQ(r.skipped_by_status, 1);
  EXPECT_EQ(r.l3, facts().l3_items - 1);

  const json before = read_json(all.out / "l3_vlm_qa_v1" / (sid + ".json"));
  const json after = read_json(one.out / "l3_vlm_qa_v1" / (sid + ".json"));
  json expected = before;
  auto& recs = expected["records"];
  recs.erase(std::remove_if(recs.begin(), recs.end(), [&](const json& x) { return x["item_id"] == rejected; }),
             recs.end());
  EXPECT_EQ(before["records"].size(), 16u);
  EXPECT_EQ(after, expected);

  // Every other file is the same, except the counts that say one record is missing.
  const auto ta = tree_bytes(all.out), tb = tree_bytes(one.out);
  ASSERT_EQ(ta.size(), tb.size());
  std::set<std::string> differing;
  for (const auto& [path, bytes] : ta)
    if (tb.at(path) != bytes) differing.insert(path);
  EXPECT_EQ(differing,
            (std::set<std::string>{"l3_vlm_qa_v1/" + sid + ".json", "manifest.json", "stats/validation.json"}));
  // In particular the references (rule answers) keep the rejected record's task.
  EXPECT_EQ(ta.at("cdqa_eval/references.jsonl"), tb.at("cdqa_eval/references.jsonl"));
  const json m = read_json(one.out / "manifest.json");
  EXPECT_EQ(m["review"]["status_counts"]["L3"]["reject"], 1);
  EXPECT_EQ(read_json(one.out / "stats/validation.json")["cdqa_annotations"]["exported"], facts().l3_items - 1);

  // A frame whose 16 records are all rejected has no L3 file, and what points to it says so;
  // include_pending never brings a reject back.
  ReleaseOptions frame = options("reject-frame");
  frame.include_pending = true;
  frame.review_status = [&](const db::ItemVersion& v) {
    return std::string(v.item_id.rfind(sid + ".L3.", 0) == 0 ? "reject" : "pending");
  };
  write_release(frame);
  EXPECT_FALSE(fs::exists(frame.out / "l3_vlm_qa_v1" / (sid + ".json")));
  EXPECT_TRUE(read_json(frame.out / "l4_cot_v1" / (sid + ".json"))["input_bundle"]["l3_path"].is_null());
  for (const auto& row : read_jsonl(frame.out / "index.jsonl"))
    if (row["sample_id"] == sid) {
      EXPECT_TRUE(row["l3_path"].is_null());
    }

  ReleaseOptions bad = options("reject-bad-status");
  bad.review_status = [](const db::ItemVersion&) { return std::string("approved"); };
  EXPECT_THROW(write_release(bad), std::runtime_error);
  EXPECT_FALSE(fs::exists(bad.out));
}

TEST(Release, L4FilesCarryEveryFieldThePublicIndexBuilderReads) {
  const ReleaseOptions o = everything_passes("l4-fields");
  write_release(o);
  const std::string prefix = o.dataset_prefix, rprefix = o.release_prefix;
  const std::regex id_re("[EI][0-9]+");
  const std::set<std::string> commands = {"GO_STRAIGHT",   "TURN_LEFT", "TURN_RIGHT",
                                          "LATERAL_SHIFT", "STOP",      "SLOW_DOWN"};
  const std::set<std::string> roles = {"context_only", "no_additional_evidence", "decision_relevant"};
  const std::set<std::string> motions = {"parked",        "stopped_at_signal", "going_straight",
                                         "moving_slowly", "turning",           "unknown"};
  auto on_disk = [&](const json& path, const std::string& pre, const fs::path& root) {
    const std::string s = path.get<std::string>();
    return s.rfind(pre, 0) == 0 && fs::is_regular_file(root / s.substr(pre.size()));
  };
  int files = 0, infra_critical = 0;
  for (const auto& e : fs::directory_iterator(o.out / "l4_cot_v1")) {
    ++files;
    const json j = read_json(e.path());
    const std::string stem = e.path().stem().string();
    const FrameRecord& f = facts().by_id.at(stem);
    EXPECT_EQ(j["split"].get<std::string>(), f.split);
    EXPECT_EQ(stem, j["split"].get<std::string>() + "_" + j["token"].get<std::string>());  // the public stem rule
    EXPECT_EQ(j["scene_token"].get<std::string>(), f.sequence_id);
    EXPECT_TRUE(on_disk(j["ego_image"], prefix, spd_root())) << j["ego_image"];
    EXPECT_TRUE(on_disk(j["infra_image"], prefix, spd_root())) << j["infra_image"];

    const json& a = j["gt_action"];
    EXPECT_TRUE(commands.count(a["command"].get<std::string>()));
    ASSERT_EQ(a["waypoints"].size(), 6u);
    for (const auto& w : a["waypoints"]) {
      ASSERT_EQ(w.size(), 2u);
      EXPECT_TRUE(w[0].is_number() && w[1].is_number());
    }
    EXPECT_EQ(a["horizon_sec"].get<double>(), 3.0);
    EXPECT_FALSE(a["natural_language"].get<std::string>().empty());

    for (const char* part : {"scene_overview", "critical_objects_v2x", "decision_reasoning"})
      EXPECT_FALSE(j["l4_cot"][part].get<std::string>().empty()) << part;

    const auto ids = j["critical_object_ids"].get<std::vector<std::string>>();
    const auto infra = j["infra_only_critical_ids"].get<std::vector<std::string>>();
    for (const auto& id : ids) EXPECT_TRUE(std::regex_match(id, id_re)) << id;
    for (const auto& id : infra) {
      EXPECT_EQ(id[0], 'I');
      EXPECT_NE(std::find(ids.begin(), ids.end(), id), ids.end());
    }
    infra_critical += static_cast<int>(infra.size());
    EXPECT_TRUE(on_disk(j["input_bundle"]["l3_path"], rprefix, o.out));
    EXPECT_TRUE(roles.count(j["trajectory_grounded_infra_role"].get<std::string>()));

    const json& table = j["critical_object_table"];
    ASSERT_EQ(table.size(), ids.size());
    for (size_t i = 0; i < table.size(); ++i) {
      const json& row = table[i];
      EXPECT_EQ(row["label"].get<std::string>(), ids[i]);
      EXPECT_EQ(row["id"].get<std::string>(), ids[i]);
      EXPECT_TRUE(row["aliases"].is_array());
      EXPECT_GE(row["distance_m"].get<double>(), 0.0);
      EXPECT_TRUE(row["instant_speed_mps"].is_number());
      EXPECT_TRUE(row["smoothed_speed_mps"].is_number());
      EXPECT_TRUE(motions.count(row["motion_state_refined"].get<std::string>()));
    }
    EXPECT_EQ(j["review_status"], "pass");
    EXPECT_EQ(j["provenance"]["item"]["drafter"], "offline");
  }
  EXPECT_EQ(files, facts().cp);
  EXPECT_GT(infra_critical, 0) << "the sample should exercise roadside-only critical objects";

  // The index: one row per CP example, the public builder's fields, its paths resolving.
  const auto index = read_jsonl(o.out / "index.jsonl");
  ASSERT_EQ(static_cast<int>(index.size()), facts().cp);
  for (const auto& row : index) {
    for (const char* k :
         {"sample_id", "token", "split", "scene_token", "ego_image", "infra_image", "l4_path", "l3_path", "target_text",
          "command", "waypoints", "horizon_sec", "critical_object_ids", "infra_only_critical_ids"})
      EXPECT_TRUE(row.contains(k)) << k;
    EXPECT_TRUE(on_disk(row["l4_path"], rprefix, o.out));
    const json l4 = read_json(o.out / row["l4_path"].get<std::string>().substr(rprefix.size()));
    EXPECT_EQ(row["waypoints"], l4["gt_action"]["waypoints"]);
    EXPECT_EQ(row["command"], l4["gt_action"]["command"]);
    EXPECT_EQ(row["critical_object_ids"], l4["critical_object_ids"]);
    EXPECT_EQ(row["target_text"].get<std::string>().rfind("Part 1 - Scene overview:\n", 0), 0u);
    EXPECT_EQ(exports::three_part_problems(row["target_text"].get<std::string>()), std::vector<std::string>{})
        << row["sample_id"];
  }

  // Byte for byte what the public builder writes from the L4 folder as it is on disk (sorted
  // file names, --l4-dir data/covlm_bench/l4_cot_v1), and the side file in the same order
  // naming who drafted each row's text.
  std::vector<fs::path> l4_files;
  for (const auto& e : fs::directory_iterator(o.out / "l4_cot_v1")) l4_files.push_back(e.path());
  std::sort(l4_files.begin(), l4_files.end());
  std::string rebuilt;
  for (const auto& p : l4_files) {
    const auto r = exports::public_index_row(p.stem().string(), read_json(p), rprefix + "l4_cot_v1");
    EXPECT_TRUE(r.missing.empty()) << p;
    rebuilt += exports::python_json_dumps(r.row) + "\n";
  }
  EXPECT_EQ(slurp(o.out / "index.jsonl"), rebuilt);
  const auto side = read_jsonl(o.out / "index_provenance.jsonl");
  ASSERT_EQ(side.size(), index.size());
  for (size_t i = 0; i < side.size(); ++i) {
    EXPECT_EQ(side[i]["sample_id"], index[i]["sample_id"]);
    EXPECT_EQ(side[i]["drafter"], "offline");
    EXPECT_EQ(side[i]["review_status"], "pass");
  }
  const json v = read_json(o.out / "stats/validation.json");
  EXPECT_EQ(v["rationales"]["drafters"], (json{{"offline", facts().cp}}));
  EXPECT_EQ(v["rationales"]["left_out_of_index"], 0);
  EXPECT_EQ(v["scene_descriptions"]["drafters"], (json{{"offline", facts().frames.size()}}));
}

// Every category a released file or the statistics show is a word of the public vocabulary,
// with the SPD class beside it in L1.
TEST(Release, CategoriesAreThePublicLoadersWords) {
  const ReleaseOptions o = everything_passes("categories");
  write_release(o);
  std::set<std::string> seen, raw;
  // (Each file is held in a variable: a range-for over a member of a temporary would dangle.)
  for (const auto& e : fs::directory_iterator(o.out / "l1_perception")) {
    const json file = read_json(e.path());
    for (const auto& obj : file["objects"]) {
      seen.insert(obj["category"].get<std::string>());
      raw.insert(obj["category_raw"].get<std::string>());
      EXPECT_EQ(obj["category"].get<std::string>(),
                category_name(public_category(obj["category_raw"].get<std::string>())));
    }
  }
  for (const auto& e : fs::directory_iterator(o.out / "l3_vlm_qa_v1")) {
    const json file = read_json(e.path());
    for (const auto& c : file["catalog"]) seen.insert(c["category"].get<std::string>());
  }
  for (const auto& e : fs::directory_iterator(o.out / "l4_cot_v1")) {
    const json file = read_json(e.path());
    for (const auto& c : file["critical_object_table"]) seen.insert(c["category"].get<std::string>());
  }
  const json stats = read_json(o.out / "stats/evidence_statistics.json");
  for (const auto& [cls, by_source] : stats["by_class_and_source"].items()) seen.insert(cls);
  for (const auto& c : seen) EXPECT_TRUE(parse_category(c)) << c;
  // The sample has classes whose lower-cased SPD name is not a public word.
  EXPECT_TRUE(raw.count("TrafficCone") || raw.count("Tricyclist") || raw.count("Barrowlist"));
}

// A passed rationale whose text the public three-part parser would reject (a "Command:" line)
// is left out of the L4 folder and the index, and the manifest says so.
TEST(Release, ARationaleThePublicParserRejectsIsLeftOutWithItsReason) {
  const fs::path db = testing::temp_dir("release-parser-db") / "work.db";
  fs::copy_file(work_db(), db);
  std::string item, sid;
  {
    db::WorkDb w(db);
    auto v = db::current_versions(w.conn(), "L4").front();
    item = v.item_id;
    sid = item.substr(0, item.size() - 3);
    json c = json::parse(v.content_json);
    c["decision_reasoning"] = c["decision_reasoning"].get<std::string>() + "\nCommand: STOP";
    v.content_json = c.dump();
    v.version_no += 1;
    v.origin = "corrected";
    v.drafter = "reviewer";
    ASSERT_TRUE(db::insert_version(w.conn(), v));
  }
  ReleaseOptions o = everything_passes("parser-reject");
  o.work_db = db;
  const ReleaseReport r = write_release(o);
  EXPECT_FALSE(fs::exists(o.out / "l4_cot_v1" / (sid + ".json")));
  EXPECT_EQ(r.l4, facts().cp - 1);
  EXPECT_EQ(r.index_rows, facts().cp - 1);
  EXPECT_EQ(r.left_out, 1);
  for (const auto& row : read_jsonl(o.out / "index.jsonl")) EXPECT_NE(row["sample_id"], sid);
  const json mi = read_json(o.out / "manifest.json")["index"];
  const std::string reason = "target_text rejected by the three-part parser: forbidden_command_field";
  EXPECT_EQ(mi["left_out_by_reason"], (json{{reason, 1}}));
  EXPECT_EQ(mi["left_out_samples"], (json::array({{{"sample_id", sid}, {"reason", reason}}})));
  EXPECT_EQ(read_json(o.out / "manifest.json")["review"]["exported"]["L4"], facts().cp - 1);
}

TEST(Release, L3FilesAndEvaluationFilesFollowTheDatabase) {
  const ReleaseOptions o = everything_passes("l3-eval");
  const ReleaseReport r = write_release(o);
  const std::string sid = first_val_cp_example(o.out);
  const json l3 = read_json(o.out / "l3_vlm_qa_v1" / (sid + ".json"));
  db::WorkDb w(work_db());
  const auto items = w.cdqa_items(sid);
  ASSERT_EQ(l3["records"].size(), 16u);
  EXPECT_EQ(l3["catalog"].size(), w.catalog(sid).size());
  for (size_t i = 0; i < items.size(); ++i) {
    const json& rec = l3["records"][i];
    EXPECT_EQ(rec["template_id"], items[i].template_id);
    EXPECT_EQ(rec["eligible"], items[i].eligible);
    EXPECT_EQ(rec["use"], items[i].use);
    for (const char* k :
         {"item_id", "question", "answer", "reason", "answer_source", "exclusion_reason", "review_status"})
      EXPECT_TRUE(rec.contains(k)) << k;
  }
  // References: the rule answers with neutral tokens, 7 per evaluation frame, all val CP examples.
  const auto refs = read_jsonl(o.out / "cdqa_eval/references.jsonl");
  int val_cp = 0;
  for (const auto& row : read_jsonl(o.out / "index.jsonl")) val_cp += row["split"] == "val" ? 1 : 0;
  EXPECT_EQ(r.eval_frames, val_cp);
  ASSERT_EQ(refs.size(), static_cast<size_t>(7 * val_cp));
  for (const auto& ref : refs) {
    EXPECT_EQ(ref["split"], "val");
    if (ref["task"] == "roadside_only_objects") {
      EXPECT_FALSE(ref.contains("options"));
      if (ref["answer"].is_array()) {
        for (const auto& t : ref["answer"]) EXPECT_EQ(t.get<std::string>()[0], 'O');
      }
    }
    if (ref["task"] == "maneuver_qa") {
      EXPECT_EQ(ref["options"].size(), 5u);
    }
  }
  // Prompts: one row per frame and condition; val has one sequence, so no shuffled rows.
  const auto prompts = read_jsonl(o.out / "cdqa_eval/prompts.jsonl");
  EXPECT_EQ(prompts.size(), static_cast<size_t>(3 * val_cp));
  for (const auto& p : prompts) {
    EXPECT_NE(p["condition"], "shuffled");
    // rules-v2: the annotated view in the release; the raw image behind the dataset prefix.
    EXPECT_EQ(p["ego_image"].get<std::string>().rfind(o.release_prefix + "cdqa_eval/images/", 0), 0u);
    EXPECT_EQ(p["ego_source_image"].get<std::string>().rfind(o.dataset_prefix, 0), 0u);
    EXPECT_EQ(p["tasks"].size(), 7u);
  }
  const auto cp = read_jsonl(o.out / "cp_eval/prompts.jsonl");
  EXPECT_EQ(cp.size(), static_cast<size_t>(val_cp));
  for (const auto& p : cp) {
    EXPECT_EQ(p["prompt"], exports::kCpPrompt);
    EXPECT_TRUE(p["shuffled_infra_image"].is_null());
  }
  // Splits list every key frame, sorted.
  std::vector<std::string> train, val;
  for (const auto& f : facts().frames) (f.split == "train" ? train : val).push_back(f.sample_id);
  std::sort(train.begin(), train.end());
  std::sort(val.begin(), val.end());
  auto lines = [](const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v) s += x + "\n";
    return s;
  };
  EXPECT_EQ(slurp(o.out / "splits/train.txt"), lines(train));
  EXPECT_EQ(slurp(o.out / "splits/val.txt"), lines(val));
  // Validation counts agree with the report.
  const json v = read_json(o.out / "stats/validation.json");
  EXPECT_EQ(v["scene_descriptions"]["exported"], r.l2);
  EXPECT_EQ(v["rationales"]["exported"], r.l4);
  EXPECT_EQ(v["cp_examples"]["val"], val_cp);
  EXPECT_EQ(v["consistency_checks"]["schema"]["checked"], r.l2 + r.l3 + r.l4);
  EXPECT_EQ(v["consistency_checks"]["future_exclusion"]["passed"], r.l2 + r.l3 + r.l4);
  // The templates copies are the files the database recorded.
  const auto meta = w.all_meta();
  EXPECT_EQ(sha256_file_hex(o.out / "templates/rules-v3.json"), meta.at("rules_sha256"));
  EXPECT_EQ(sha256_file_hex(o.out / "templates/cdqa-eval-bundle-v1.json"), meta.at("eval_bundle_sha256"));
  EXPECT_EQ(sha256_file_hex(o.out / "templates/draft-prompts-v1.json"), meta.at("prompts_sha256"));
}

TEST(Release, PrefixesAreJoinedWithOneSeparator) {
  ReleaseOptions o = everything_passes("prefixes");
  o.dataset_prefix = "images";
  o.release_prefix = "";
  write_release(o);
  const auto index = read_jsonl(o.out / "index.jsonl");
  ASSERT_FALSE(index.empty());
  EXPECT_EQ(index[0]["ego_image"].get<std::string>().rfind("images/vehicle-side/", 0), 0u) << index[0]["ego_image"];
  EXPECT_TRUE(fs::is_regular_file(o.out / index[0]["l4_path"].get<std::string>()));  // release-relative
}

TEST(Release, ShuffledControlsComeFromAnotherSequenceOfTheSameSplitAndNeverRepeat) {
  ReleaseOptions o = everything_passes("controls");
  o.eval_split = "train";
  const ReleaseReport r = write_release(o);
  const json c = read_json(o.out / "controls/shuffled.json");
  EXPECT_EQ(c["seed"].get<uint64_t>(), o.control_seed);
  std::set<std::string> donors, recipients;
  for (const auto& a : c["assignments"]) {
    const FrameRecord& f = facts().by_id.at(a["sample_id"].get<std::string>());
    const FrameRecord& d = facts().by_id.at(a["donor_sample_id"].get<std::string>());  // any key frame
    EXPECT_EQ(f.split, "train");
    EXPECT_EQ(d.split, f.split);
    EXPECT_NE(d.sequence_id, f.sequence_id);
    EXPECT_EQ(a["donor_infra_image"], o.dataset_prefix + d.infra_image);
    EXPECT_TRUE(donors.insert(a["donor_infra_image"].get<std::string>()).second) << "donor used twice";
    recipients.insert(f.sample_id);
  }
  EXPECT_EQ(static_cast<int>(recipients.size()), r.eval_frames);
  EXPECT_GT(r.eval_frames, 0);
  // With train evaluated, its shuffled prompts carry the donors' images.
  EXPECT_EQ(r.controls, r.eval_frames);
  std::map<std::string, std::string> donor_of, donor_sample;
  for (const auto& a : c["assignments"]) {
    donor_of[a["sample_id"]] = a["donor_infra_image"];
    donor_sample[a["sample_id"]] = a["donor_sample_id"];
  }
  int shuffled = 0;
  for (const auto& p : read_jsonl(o.out / "cdqa_eval/prompts.jsonl"))
    if (p["condition"] == "shuffled") {
      ++shuffled;
      // rules-v2: the donor's annotated roadside view; its raw image is the donor's.
      EXPECT_EQ(p["roadside_image"]["source_image"], donor_of.at(p["sample_id"]));
      EXPECT_EQ(p["roadside_image"]["path"],
                o.release_prefix + "cdqa_eval/images/" + donor_sample.at(p["sample_id"]) + ".roadside.jpg");
    }
  EXPECT_EQ(shuffled, r.eval_frames);

  // The default (val) evaluation: val has one sequence, which is reported, not faked.
  const ReleaseOptions ov = everything_passes("controls-val");
  const ReleaseReport rv = write_release(ov);
  ASSERT_EQ(rv.warnings.size(), 1u);
  EXPECT_NE(rv.warnings[0].find("no shuffled controls"), std::string::npos);
  EXPECT_EQ(rv.controls, 0);
  const json cv = read_json(ov.out / "controls/shuffled.json");
  EXPECT_TRUE(cv["assignments"].empty());
  ASSERT_EQ(cv["splits"].size(), 1u);
  EXPECT_EQ(cv["splits"][0]["split"], "val");
  EXPECT_FALSE(cv["splits"][0]["assigned"].get<bool>());
  EXPECT_NE(cv["splits"][0]["reason"].get<std::string>().find("one sequence"), std::string::npos);

  // Same seed, same assignment; another seed, another.
  ReleaseOptions same = everything_passes("controls-same"), other = everything_passes("controls-other");
  same.eval_split = other.eval_split = "train";
  other.control_seed = o.control_seed + 1;
  write_release(same);
  write_release(other);
  EXPECT_EQ(slurp(same.out / "controls/shuffled.json"), slurp(o.out / "controls/shuffled.json"));
  EXPECT_NE(read_json(other.out / "controls/shuffled.json")["assignments"], c["assignments"]);
}

TEST(ReleaseControls, AssignmentsHoldTheirInvariantsAndImpossibleSplitsAreReported) {
  auto frames_of = [](const std::vector<int>& sizes, const std::string& split) {
    std::vector<exports::ControlFrame> v;
    for (size_t s = 0; s < sizes.size(); ++s)
      for (int k = 0; k < sizes[s]; ++k) {
        const std::string id = split + "_" + std::to_string(s) + "_" + std::to_string(100 + k);
        v.push_back({id, split, "seq" + std::to_string(s), "img/" + id + ".jpg"});
      }
    return v;
  };
  auto check = [](const std::vector<exports::ControlFrame>& rec, const std::vector<exports::ControlFrame>& don,
                  uint64_t seed) {
    const auto c = exports::assign_shuffled_controls(rec, don, seed);
    ASSERT_EQ(c.splits.size(), 1u);
    ASSERT_TRUE(c.splits[0].assigned) << c.splits[0].reason;
    std::map<std::string, std::string> seq;
    for (const auto& f : don) seq[f.sample_id] = f.sequence_id;
    for (const auto& f : rec) seq[f.sample_id] = f.sequence_id;
    std::set<std::string> donors;
    for (const auto& a : c.assignments) {
      EXPECT_NE(seq.at(a.donor_sample_id), seq.at(a.sample_id));
      EXPECT_EQ(a.donor_infra_image, "img/" + a.donor_sample_id + ".jpg");
      EXPECT_TRUE(donors.insert(a.donor_sample_id).second) << "donor used twice";
    }
    EXPECT_EQ(c.assignments.size(), rec.size());
    EXPECT_TRUE(std::is_sorted(c.assignments.begin(), c.assignments.end(),
                               [](const auto& x, const auto& y) { return x.sample_id < y.sample_id; }));
  };
  // Every frame a recipient and a donor (a permutation), down to the tight cases: one sequence
  // of exactly half the frames, or two frames.
  for (const auto& sizes :
       std::vector<std::vector<int>>{{5, 5}, {10, 3, 7}, {1, 1}, {8, 1, 1, 1, 1, 1, 1, 1, 1}, {30, 29, 31, 2}})
    for (uint64_t seed = 0; seed < 50; ++seed) check(frames_of(sizes, "val"), frames_of(sizes, "val"), seed);
  // Recipients a subset of the donors (CP examples among key frames), uneven sequences.
  auto all = frames_of({10, 9}, "val");
  std::vector<exports::ControlFrame> some;
  for (size_t i = 0; i < all.size(); i += 2) some.push_back(all[i]);
  for (uint64_t seed = 0; seed < 50; ++seed) check(some, all, seed);
  // Impossible: one sequence; a sequence with more frames than the others together.
  for (const auto& sizes : std::vector<std::vector<int>>{{6}, {6, 2, 1}}) {
    const auto c = exports::assign_shuffled_controls(frames_of(sizes, "val"), frames_of(sizes, "val"), 1);
    EXPECT_FALSE(c.splits[0].assigned);
    EXPECT_FALSE(c.splits[0].reason.empty());
    EXPECT_TRUE(c.assignments.empty());
  }
  // Splits are drawn apart: adding train frames leaves val's assignment as it was.
  auto val_only = exports::assign_shuffled_controls(frames_of({4, 4, 4}, "val"), frames_of({4, 4, 4}, "val"), 9);
  auto both = frames_of({4, 4, 4}, "val");
  for (auto& f : frames_of({3, 3}, "train")) both.push_back(f);
  auto with_train = exports::assign_shuffled_controls(both, both, 9);
  std::vector<exports::ControlAssignment> val_part;
  for (const auto& a : with_train.assignments)
    if (a.split == "val") val_part.push_back(a);
  ASSERT_EQ(val_part.size(), val_only.assignments.size());
  for (size_t i = 0; i < val_part.size(); ++i)
    EXPECT_EQ(val_part[i].donor_sample_id, val_only.assignments[i].donor_sample_id);
  // Another seed, another draw.
  const auto a = exports::assign_shuffled_controls(some, all, 1), b = exports::assign_shuffled_controls(some, all, 2);
  bool differs = false;
  for (size_t i = 0; i < a.assignments.size(); ++i)
    differs |= a.assignments[i].donor_sample_id != b.assignments[i].donor_sample_id;
  EXPECT_TRUE(differs);
}

TEST(ReleaseControls, SplitMix64MatchesTheReferenceSequence) {
  covlm::SplitMix64 g{0};
  EXPECT_EQ(g.next(), 0xe220a8397b1dcdafULL);
  EXPECT_EQ(g.next(), 0x6e789e6aa1b965f4ULL);
  EXPECT_EQ(g.next(), 0x06c45d188009454fULL);
  covlm::SplitMix64 r{42};
  std::vector<int> hits(7, 0);
  for (int i = 0; i < 7000; ++i) ++hits[r.below(7)];
  for (int h : hits) EXPECT_GT(h, 800);
  EXPECT_THROW(r.below(0), std::invalid_argument);
}

TEST(Release, TheManifestListsEveryOtherFileWithItsHash) {
  const ReleaseOptions o = everything_passes("manifest");
  const ReleaseReport r = write_release(o);
  const json m = read_json(o.out / "manifest.json");
  std::set<std::string> listed;
  std::string previous;
  int64_t bytes = 0;
  for (const auto& f : m["files"]) {
    const std::string path = f["path"];
    EXPECT_LT(previous, path) << "sorted by path";
    previous = path;
    listed.insert(path);
    EXPECT_EQ(f["sha256"].get<std::string>(), sha256_file_hex(o.out / path)) << path;
    EXPECT_EQ(f["size"].get<int64_t>(), static_cast<int64_t>(fs::file_size(o.out / path))) << path;
    bytes += f["size"].get<int64_t>();
  }
  std::set<std::string> on_disk;
  for (const auto& [path, b] : tree_bytes(o.out)) on_disk.insert(path);
  on_disk.erase("manifest.json");
  EXPECT_EQ(listed, on_disk);
  EXPECT_EQ(r.files, static_cast<int>(listed.size()) + 1);
  EXPECT_EQ(r.bytes, bytes + static_cast<int64_t>(fs::file_size(o.out / "manifest.json")));

  const json& p = m["provenance"];
  db::WorkDb w(work_db());
  EXPECT_EQ(p["files_used"]["rules"]["sha256"], w.meta("rules_sha256").value());
  EXPECT_EQ(p["files_used"]["rules"]["version"], "rules-v3");
  EXPECT_EQ(p["files_used"]["cdqa_templates"]["sha256"], w.meta("templates_sha256").value());
  EXPECT_EQ(p["files_used"]["draft_prompts"]["version"], w.meta("prompts_version").value());
  EXPECT_EQ(p["drafters"], json::array({"offline"}));
  EXPECT_EQ(p["models"], json::array({"covlm-offline-drafter-v1"}));
  EXPECT_FALSE(p["toolkit_version"].get<std::string>().empty());
  EXPECT_EQ(m["review"]["status_counts"]["L4"]["pass"], r.l4);
}

TEST(Release, AFailureMidwayLeavesNoPartialOutput) {
  // A review source that fails after a while (a decisions file going bad mid-read).
  // The callback checks that the release was indeed half written when it fails.
  ReleaseOptions o = options("fail-midway");
  int calls = 0;
  size_t staged_files = 0;
  o.review_status = [&](const db::ItemVersion&) -> std::string {
    if (++calls > facts().versions / 2) {
      for (const auto& e : fs::directory_iterator(o.out.parent_path()))
        for (const auto& f : fs::recursive_directory_iterator(e.path())) staged_files += f.is_regular_file() ? 1 : 0;
      throw std::runtime_error("injected failure");
    }
    return "pass";
  };
  EXPECT_THROW(write_release(o), std::runtime_error);
  EXPECT_GT(staged_files, facts().frames.size() * 2) << "the failure should come after the L1 files and some others";
  EXPECT_FALSE(fs::exists(o.out));
  EXPECT_TRUE(leftovers(o.out).empty());

  // An existing release survives a failed replacement untouched.
  ReleaseOptions good = everything_passes("fail-replace");
  write_release(good);
  const auto before = tree_bytes(good.out);
  ReleaseOptions failing = good;
  failing.force = true;
  failing.templates_dir = testing::temp_dir("release-empty-templates");  // the build's files are not there
  EXPECT_THROW(write_release(failing), std::runtime_error);
  EXPECT_EQ(tree_bytes(good.out), before);
  EXPECT_TRUE(leftovers(good.out).empty());

  // Without force an existing folder is an error, and nothing is written.
  EXPECT_THROW(write_release(good), std::runtime_error);
  EXPECT_EQ(tree_bytes(good.out), before);

  // A parent that cannot hold folders.
  const fs::path file = testing::temp_dir("release-parent-file") / "plain-file";
  std::ofstream(file) << "x";
  ReleaseOptions blocked = everything_passes("fail-parent");
  blocked.out = file / "release";
  EXPECT_ANY_THROW(write_release(blocked));
  EXPECT_FALSE(fs::exists(blocked.out));
  EXPECT_EQ(slurp(file), "x");

  // A release folder that holds the work database is refused before anything is touched.
  ReleaseOptions onto_db = everything_passes("fail-db");
  onto_db.out = work_db().parent_path();
  onto_db.force = true;
  EXPECT_THROW(write_release(onto_db), std::runtime_error);
  EXPECT_TRUE(fs::is_regular_file(work_db()));

  // Nor is a release inside the source tree, which is never written to.
  const auto spd_before = tree_bytes(spd_root());
  ReleaseOptions onto_spd = everything_passes("fail-spd");
  onto_spd.out = spd_root() / "release";
  EXPECT_THROW(write_release(onto_spd), std::runtime_error);
  EXPECT_EQ(tree_bytes(spd_root()).size(), spd_before.size());

  ReleaseOptions no_db = options("fail-no-db");
  no_db.work_db = no_db.out.parent_path() / "missing.db";
  EXPECT_THROW(write_release(no_db), std::runtime_error);
  EXPECT_FALSE(fs::exists(no_db.work_db));
}

}  // namespace
}  // namespace covlm
