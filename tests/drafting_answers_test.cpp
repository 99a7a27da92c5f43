// Answers held to their form: whatever types a model puts in its JSON, the item fails a check
// (stored with the failure, asked again) and no later stage - the checks stage, the release -
// stops on it; a model that answers nonsense in the right types passes nothing.
#include "builder/drafts/answer_checks.h"
#include "builder/drafts/evaluate.h"
#include "builder/drafts/offline.h"
#include "builder/drafts/prompts.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "db/drafts_db.h"
#include "db/stats.h"
#include "exports/release.h"
#include "tests/model_server.h"

#include <gtest/gtest.h>

#include <map>
#include <set>

namespace covlm {
namespace {
using namespace covlm::testing;

const std::vector<json>& wrong_values() {
  static const std::vector<json> v = {json(7), json::array({1, 2}), json(), json{{"a", 1}}, json(true), json(2.5)};
  return v;
}

std::vector<std::string> fields_of(const std::string& schema) {
  if (schema == "covlm_l2_scene_description") return {"ego_view", "roadside_view", "complementary_observations"};
  if (schema == "covlm_l4_rationale")
    return {"scene_overview", "critical_objects_v2x", "decision_reasoning", "trajectory_grounded_infra_role"};
  return {"answer", "reason"};
}

// A good answer with field (n mod fields) replaced by wrong value (n / fields mod values).
std::string with_wrong_type(const Seen& s, int n) {
  json j = json::parse(good_content(s));
  const auto f = fields_of(s.schema);
  const size_t k = static_cast<size_t>(n);
  j[f[k % f.size()]] = wrong_values()[(k / f.size()) % wrong_values().size()];
  return j.dump();
}

TEST(DraftingAnswers, NonStringAnswerOfARuleTemplateIsACheckFailureNotACrash) {
  const fs::path dbp = rule_db("answers-nonstring");
  std::atomic<int> k{0};
  ModelServer server([&](const Seen& s) {
    Reply r;
    if (s.schema == "covlm_l3_cdqa_record") {
      json j = json::parse(good_content(s));
      j["answer"] = wrong_values()[static_cast<size_t>(k++) % wrong_values().size()];
      r.content = j.dump();
    }
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2, covlm::Layer::L3};
  o.max_attempts = 2;
  DraftReport r;
  ASSERT_NO_THROW(r = run_drafts(o));
  db::WorkDb w(dbp);
  const int64_t frames = count(w, "SELECT COUNT(*) FROM frames");
  // rules-v2: an L3 record whose rule answer does not exist is not an item.
  const int64_t l3_items = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L3'");
  EXPECT_EQ(r.passed, frames);  // the L2 descriptions
  EXPECT_EQ(r.kept_with_failures, l3_items);
  EXPECT_EQ(r.reasks, l3_items);
  for (const auto& v : db::current_versions(w.conn(), "L3")) {
    EXPECT_EQ(v.draft_status, "failed_checks") << v.item_id;
    EXPECT_EQ(v.attempts, 2);
    bool stated = false;
    for (const auto& c : v.checks)
      for (const auto& m : c.messages) stated |= c.check == "schema" && m.find("field 'answer' is ") == 0;
    EXPECT_TRUE(stated) << v.item_id;
  }
  // The retry prompt said what was wrong.
  int told = 0;
  for (const auto& s : server.seen()) told += s.text.find("schema: field 'answer' is ") != std::string::npos;
  EXPECT_EQ(told, l3_items);
  // The checks stage reads the stored drafts and agrees, word for word.
  CheckStageReport c;
  ASSERT_NO_THROW(c = run_check_stage(o));
  EXPECT_EQ(c.changed, 0);
  EXPECT_EQ(c.versions, frames + l3_items);
  // A rerun against a good server has nothing left to do and duplicates nothing.
  server.set_script({});
  const DraftReport again = run_drafts(o);
  EXPECT_EQ(again.drafted, 0);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), frames + l3_items);
}

TEST(DraftingAnswers, EveryFieldOfTheWrongTypeIsStoredAsAFailureAndNoLaterStageStops) {
  // An L2 description that fails its checks leaves its frame's L3/L4 unasked: the L2 answers
  // of the wrong type go to a database of their own, the L3/L4 ones follow good L2 answers.
  const fs::path l2db = rule_db("answers-types-l2");
  const fs::path dbp = rule_db("answers-types");
  std::mutex m;
  std::map<std::string, int> per_schema;
  bool wrong_l2 = true;
  ModelServer server([&](const Seen& s) {
    Reply r;
    std::lock_guard<std::mutex> l(m);
    if (wrong_l2 || s.schema != "covlm_l2_scene_description") r.content = with_wrong_type(s, per_schema[s.schema]++);
    return r;
  });
  DraftOptions o = http_options(l2db, server);
  o.max_attempts = 1;
  o.layers = {covlm::Layer::L2};
  DraftReport r;
  ASSERT_NO_THROW(r = run_drafts(o));
  EXPECT_EQ(r.drafted, r.items);
  EXPECT_EQ(r.passed, 0);
  std::set<std::string> messages, kinds;
  auto collect = [&](db::WorkDb& w) {
    for (const auto& v : db::current_versions(w.conn())) {
      if (v.draft_status == "passed") continue;
      for (const auto& c : v.checks)
        if (c.check == "schema")
          for (const auto& msg : c.messages) {
            messages.insert(msg.substr(0, msg.find(" is ")));
            kinds.insert(msg.substr(msg.find(" is ") + 4));
          }
    }
  };
  {
    db::WorkDb w(l2db);
    collect(w);
  }
  {
    std::lock_guard<std::mutex> l(m);
    wrong_l2 = false;
  }
  o.work_db = dbp;
  o.layers = {kDraftedLayers.begin(), kDraftedLayers.end()};
  ASSERT_NO_THROW(r = run_drafts(o));
  EXPECT_EQ(r.drafted, r.items);
  db::WorkDb w(dbp);
  const int64_t l2 = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L2'");
  EXPECT_EQ(r.passed, l2);  // the good L2 descriptions only
  for (const auto& v : db::current_versions(w.conn())) {
    if (v.item_id.find(".L2") == std::string::npos) {
      EXPECT_EQ(v.draft_status, "failed_checks") << v.item_id;
    }
  }
  collect(w);
  // Every kind of wrong value was met and named.
  for (const char* k : {"a number, expected a string", "an array, expected a string", "null, expected a string",
                        "an object, expected a string", "a boolean, expected a string"})
    EXPECT_TRUE(kinds.count(k)) << k;
  for (const char* f : {"ego_view", "roadside_view", "complementary_observations", "answer", "reason", "scene_overview",
                        "critical_objects_v2x", "decision_reasoning", "trajectory_grounded_infra_role"})
    EXPECT_TRUE(messages.count("field '" + std::string(f) + "'")) << f;
  CheckStageReport c;
  ASSERT_NO_THROW(c = run_check_stage(o));
  EXPECT_EQ(c.changed, 0);
  EXPECT_EQ(c.passed, l2);
  // The release reads every stored draft too.
  exports::ReleaseOptions ro;
  ro.work_db = dbp;
  ro.out = dbp.parent_path() / "release";
  ro.include_pending = true;
  EXPECT_NO_THROW(exports::write_release(ro));
  const auto st = db::rule_layer_stats(w);
  EXPECT_EQ(st["drafts"]["checks"]["schema"]["L4"]["passed"], 0);
}


fs::path rules_v2() { return templates_dir() / "rules-v2.json"; }

bool failed(const drafts::Evaluation& e, const std::string& check) {
  for (const auto& c : e.checks)
    if (c.check == check) return !c.passed;
  return false;
}
bool ran(const drafts::Evaluation& e, const std::string& check) {
  for (const auto& c : e.checks)
    if (c.check == check) return true;
  return false;
}

TEST(DraftingAnswers, BananaModelPassesNoL3Item) {
  const fs::path dbp = rule_db("answers-banana");
  ModelServer server([](const Seen& s) {
    Reply r;
    if (s.schema == "covlm_l3_cdqa_record") r.content = json{{"answer", "banana"}, {"reason", "banana"}}.dump();
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2, covlm::Layer::L3};
  o.rules_file = rules_v2();
  o.max_attempts = 2;
  const DraftReport r = run_drafts(o);
  db::WorkDb w(dbp);
  const int64_t frames = count(w, "SELECT COUNT(*) FROM frames");
  // rules-v2: an L3 record whose rule answer does not exist is not an item.
  const int64_t l3_items = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L3'");
  EXPECT_EQ(r.passed, frames);  // the L2 descriptions only
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions v JOIN items i USING(item_id) WHERE i.layer = 'L3' AND "
                     "v.draft_status = 'passed'"),
            0);
  EXPECT_EQ(r.reasks, l3_items);
  const auto st = db::rule_layer_stats(w);
  EXPECT_EQ(st["drafts"]["checks"]["answer_form"]["L3"]["checked"], l3_items);
  EXPECT_EQ(st["drafts"]["checks"]["answer_form"]["L3"]["passed"], 0);
  EXPECT_EQ(run_check_stage(o).changed, 0);
  server.set_script({});
  EXPECT_EQ(run_drafts(o).drafted, 0);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), frames + l3_items);
}

// Offline drafts pass answer_form and record_consistency; a wrong answer of every form fails.
TEST(DraftingAnswers, OfflineAnswersHaveTheirFormAndAWrongAnswerOfEveryFormFails) {
  const fs::path dbp = rule_db("answers-forms");
  const Rules rules = load_rules(rules_v2());
  ASSERT_TRUE(rules.record_consistency);
  const TemplateSet templates = load_templates(templates_dir());
  const drafts::PromptSet prompts = drafts::load_prompts(drafts::default_prompts_path());
  db::WorkDb w(dbp);
  std::map<std::string, int> wrong_tested, behavior_tested, risk_tested;
  int consistency_checked = 0;
  for (const FrameRecord& f : w.frames()) {
    const auto ctx = load_frame_context(w, f);
    for (const CdqaItem& item : ctx->cdqa) {
      const CdqaTemplate& tpl = *templates.find(item.template_id);
      auto judge = [&](const std::string& answer) {
        return drafts::evaluate_l3(json{{"answer", answer}, {"reason", "From the records."}}.dump(), *ctx, item, tpl,
                                   prompts, rules, &templates);
      };
      const json offline = drafts::offline_l3(*ctx, item, tpl, rules);
      const auto ok = drafts::evaluate_l3(offline.dump(), *ctx, item, tpl, prompts, rules, &templates);
      EXPECT_TRUE(ok.passed()) << item.template_id << ": " << offline.dump() << " " << json(ok.failures).dump();
      consistency_checked += ran(ok, "record_consistency");
      const bool no_subject = !tpl.objects.empty() && (item.slot_tokens.empty() || !ctx->by_token(item.slot_tokens[0]));
      std::vector<std::string> wrong = {"banana"};
      if (no_subject) wrong.push_back(tpl.options.empty() ? "[E1]" : tpl.options[0]);
      else if (tpl.answer_form == "option") wrong.push_back("E. None of these");
      else if (tpl.answer_form == "token_list") wrong.insert(wrong.end(), {"[E99]", "[E1], [E1]", "E1 then I1"});
      else if (tpl.answer_form == "open_list") wrong.insert(wrong.end(), {"Swerve wildly", "Slow down, Fly"});
      else if (tpl.answer_form == "token_and_text" || tpl.answer_form == "token_and_factor")
        wrong.insert(wrong.end(), {"[E1]: it is close", "It is [I99] here", "[I99]: far"});
      else if (tpl.answer_form == "distance") wrong.insert(wrong.end(), {"far away", "about 7 m or so"});
      for (const auto& a : wrong) {
        const auto e = judge(a);
        EXPECT_TRUE(failed(e, "answer_form")) << item.template_id << ": " << a;
        ++wrong_tested[tpl.answer_form + (no_subject ? " (no object)" : "")];
      }
      // Behaviour and risk options that contradict the records.
      const IdentifiedObject* subject = no_subject || item.slot_tokens.empty() ? nullptr : ctx->by_token(item.slot_tokens[0]);
      if (subject && drafts::is_behavior_template(tpl.id))
        if (const auto b = drafts::recorded_behavior(*subject->record, *rules.record_consistency))
          for (const auto& opt : tpl.options)
            if (opt != b->option) {
              const auto e = judge(opt);
              EXPECT_TRUE(failed(e, "record_consistency")) << opt << " vs " << b->option;
              EXPECT_FALSE(failed(e, "answer_form"));
              ++behavior_tested[b->option];
            }
      if (subject && drafts::is_risk_template(tpl.id))
        for (const char* opt : {"Low", "High"})
          if (!drafts::risk_inconsistency(opt, *subject, *rules.record_consistency).empty()) {
            EXPECT_TRUE(failed(judge(opt), "record_consistency")) << opt;
            ++risk_tested[opt];
          }
    }
  }
  for (const char* form : {"option", "token_list", "open_list", "token_and_text", "token_and_factor", "distance"})
    EXPECT_GT(wrong_tested[form], 0) << form;
  EXPECT_GT(behavior_tested.size(), 0u);
  EXPECT_GT(risk_tested["Low"] + risk_tested["High"], 0);
  EXPECT_GT(consistency_checked, 0);

  // The offline drafter's whole run passes, record_consistency included.
  DraftOptions o;
  o.drafter = "offline";
  o.log = nullptr;
  o.work_db = dbp;
  o.rules_file = rules_v2();
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.passed, r.items);
  const auto st = db::rule_layer_stats(w);
  EXPECT_GT(st["drafts"]["checks"]["record_consistency"]["L3"]["checked"].get<int64_t>(), 0);
  EXPECT_EQ(st["drafts"]["checks"]["answer_form"]["L3"]["passed"], st["drafts"]["checks"]["answer_form"]["L3"]["checked"]);
}

TEST(DraftingAnswers, RulesV2MustStateTheConsistencyThresholdsAndV1MustNot) {
  const fs::path dir = testing::temp_dir("answers-rules");
  json v2 = json::parse(slurp(rules_v2()));
  v2.erase("record_consistency");
  std::ofstream(dir / "no-section.json") << v2.dump();
  try {
    load_rules(dir / "no-section.json");
    ADD_FAILURE() << "loaded a rules-v2 file without record_consistency";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("record_consistency"), std::string::npos) << e.what();
  }
  json v1 = json::parse(slurp(templates_dir() / "rules-v1.json"));
  EXPECT_FALSE(load_rules(templates_dir() / "rules-v1.json").record_consistency);
  v1["record_consistency"] = json::parse(slurp(rules_v2()))["record_consistency"];
  std::ofstream(dir / "v1-with.json") << v1.dump();
  EXPECT_THROW(load_rules(dir / "v1-with.json"), std::runtime_error);
}

// A message quoting the start of a non-JSON answer never cuts a character in two (the
// database stores messages as JSON, which must be valid UTF-8).
TEST(DraftingAnswers, QuotedAnswersStayValidUtf8) {
  const fs::path dbp = rule_db("answers-utf8");
  db::WorkDb w(dbp);
  const auto ctx = load_frame_context(w, w.frames()[0]);
  const drafts::PromptSet prompts = drafts::load_prompts(drafts::default_prompts_path());
  const Rules rules = load_rules(templates_dir() / "rules-v1.json");
  const std::string content = std::string(79, 'x') + "\u00e9\u00e9\u00e9 not json";
  const auto e = drafts::evaluate_l2(json::parse("\"" + content + "\"").get<std::string>(), *ctx, prompts, rules);
  ASSERT_FALSE(e.passed());
  EXPECT_NO_THROW(json(e.failures).dump());
}

}  // namespace
}  // namespace covlm
