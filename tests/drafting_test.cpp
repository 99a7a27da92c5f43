// The drafts stage end to end: a generated tree, the rule stages, then drafting against a real
// HTTP server on 127.0.0.1 that plays a model (answers from the prompt, corrects itself when the
// retry prompt quotes the recomputed answer) and is told per test how to misbehave; and the
// offline drafter. The kill test runs the covlm binary and kills it mid-run.
#include "db/drafts_db.h"
#include "db/request_cache.h"
#include "db/stats.h"
#include "tests/model_server.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <thread>


namespace covlm {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;
using namespace covlm::testing;

TEST(Drafting, OverHttpDraftsEveryLayerWithProvenanceAndReasksRuleContradictions) {
  const fs::path dbp = rule_db("http");
  ModelServer server;
  const DraftReport r = run_drafts(http_options(dbp, server));
  db::WorkDb w(dbp);
  const int64_t frames = count(w, "SELECT COUNT(*) FROM frames");
  const int64_t cp = count(w, "SELECT COUNT(*) FROM frames WHERE complete_horizon = 1");
  ASSERT_GT(frames, 8);
  ASSERT_GT(cp, 0);
  // rules-v2: a rule answer that does not exist (stored empty) is not an item.
  const int64_t not_drafted = count(w, "SELECT COUNT(*) FROM cdqa_items WHERE answer_source = 'rule' AND rule_answer = ''");
  const int64_t rule_items = count(w, "SELECT COUNT(*) FROM cdqa_items WHERE answer_source = 'rule'") - not_drafted;
  const int64_t rd2_items = count(w, "SELECT COUNT(*) FROM items WHERE template_id = 'relative_distance_2'");
  EXPECT_EQ(r.items, frames * 17 + cp - not_drafted);
  EXPECT_EQ(r.drafted, r.items);
  EXPECT_EQ(r.passed, r.items);
  EXPECT_EQ(r.no_draft, 0);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), r.items);
  // The model's first answer to a rule-computed template ("Continue") disagrees with the
  // recomputed one; the retry quotes it and the second answer agrees.
  EXPECT_GE(r.reasks, rule_items - frames);
  EXPECT_EQ(r.requests_sent, r.items + r.reasks);
  EXPECT_EQ(server.requests(), r.requests_sent);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions v JOIN items i USING(item_id) WHERE i.layer = 'L3' "
                     "AND i.template_id = 'relative_distance_2' AND v.attempts = 2"),
            rd2_items);
  // Each frame's two images are encoded once for its 17 or 18 requests.
  EXPECT_EQ(r.image_encodings, static_cast<size_t>(2 * frames));

  const auto v = db::current_version(w.conn(), db::item_id_for(w.frames()[0].sample_id, "L3", "relative_distance_2"));
  ASSERT_TRUE(v);
  EXPECT_EQ(v->drafter, "http");
  EXPECT_EQ(v->model, "Qwen/Qwen3-VL-32B-Instruct");
  EXPECT_EQ(v->server_model, "served-qwen3-vl");
  EXPECT_EQ(v->prompt_sha256.size(), 64u);
  EXPECT_EQ(v->request_key.size(), 64u);
  const json params = json::parse(v->params_json);
  EXPECT_EQ(params["temperature"], 0.0);
  EXPECT_EQ(params["image_pixel_budget"], 128 * 1024);
  const json images = json::parse(v->image_hashes_json);
  ASSERT_EQ(images.size(), 2u);
  EXPECT_EQ(images[0]["source_sha256"].get<std::string>().size(), 64u);
  const json a = json::parse(v->content_json);
  EXPECT_EQ(a["answer"], a["drafted_answer"]);
  EXPECT_EQ(a["answer_source"], "rule");
  const auto att = db::attempts(w.conn(), v->item_id);
  ASSERT_EQ(att.size(), 2u);
  EXPECT_EQ(att[0].status, "failed_checks");
  EXPECT_NE(att[0].failures_json.find("rule_answer"), std::string::npos);
  // The retry prompt stated the failure.
  bool stated = false;
  for (const auto& s : server.seen()) stated |= s.text.find("failed the annotation checks") != std::string::npos;
  EXPECT_TRUE(stated);

  // Stats count each check per layer.
  const auto st = db::rule_layer_stats(w);
  EXPECT_EQ(st["drafts"]["checks"]["schema"]["L2"]["passed"], frames);
  EXPECT_EQ(st["drafts"]["checks"]["rule_answer"]["L3"]["checked"], rule_items);
  EXPECT_EQ(st["drafts"]["layers"]["L4"]["drafted"], cp);
}

TEST(Drafting, RerunAsksNothingCachedAndRefreshAsksAgain) {
  const fs::path dbp = rule_db("cache");
  ModelServer server;
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  const DraftReport first = run_drafts(o);
  const int asked = server.requests();
  ASSERT_EQ(first.drafted, first.items);
  // Lost versions (say, a database restored from before the commit) are replayed from the cache.
  {
    db::WorkDb w(dbp);
    w.conn().exec("DELETE FROM item_versions");
  }
  const DraftReport again = run_drafts(o);
  EXPECT_EQ(server.requests(), asked);
  EXPECT_EQ(again.cache_hits, first.items);
  EXPECT_EQ(again.drafted, first.items);
  {
    db::WorkDb w(dbp);
    w.conn().exec("DELETE FROM item_versions");
  }
  o.refresh = true;
  const DraftReport refreshed = run_drafts(o);
  EXPECT_EQ(server.requests(), asked + static_cast<int>(first.items));
  EXPECT_EQ(refreshed.cache_hits, 0);
}

TEST(Drafting, FailingDraftIsAskedAgainThenKeptWithItsFailures) {
  const fs::path dbp = rule_db("failing");
  ModelServer server([](const Seen& s) {
    Reply r;
    if (s.schema == "covlm_l2_scene_description")
      r.content = json{{"ego_view", "Clear."}, {"roadside_view", "Wide."},
                       {"complementary_observations", "Waypoints: [1.0, 2.0], [3.0, 4.5]"}}
                      .dump();
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  o.max_attempts = 3;
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.kept_with_failures, r.items);
  EXPECT_EQ(r.reasks, 2 * r.items);
  EXPECT_EQ(server.requests(), 3 * r.items);
  db::WorkDb w(dbp);
  const auto v = db::current_version(w.conn(), db::item_id_for(w.frames()[0].sample_id, "L2"));
  ASSERT_TRUE(v);
  EXPECT_EQ(v->draft_status, "failed_checks");
  EXPECT_EQ(v->attempts, 3);
  std::set<std::string> failed;
  for (const auto& c : v->checks)
    if (!c.passed) failed.insert(c.check);
  EXPECT_EQ(failed, (std::set<std::string>{"target_separation", "future_exclusion"}));
  const auto seen = server.seen();
  int with_failures = 0;
  for (const auto& s : seen) with_failures += s.text.find("target_separation:") != std::string::npos;
  EXPECT_EQ(with_failures, 2 * r.items);
}

TEST(Drafting, MalformedTruncatedAndSchemaBreakingAnswersAreAskedAgain) {
  const fs::path dbp = rule_db("malformed");
  std::atomic<int> k{0};
  ModelServer server([&](const Seen& s) {
    Reply r;
    if (s.text.find("failed the annotation checks") != std::string::npos) return r;  // then a good answer
    switch (k++ % 3) {
      case 0: r.content = "Sure! Here is the description: the road is clear."; break;
      case 1: r.content = "{\"ego_view\": \"The road"; r.finish_reason = "length"; break;
      default: r.content = json{{"ego_view", 3}, {"extra", "x"}}.dump(); break;
    }
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.passed, r.items);
  EXPECT_EQ(r.reasks, r.items);
  db::WorkDb w(dbp);
  std::set<std::string> first_failures;
  for (const auto& it : db::items(w.conn(), "L2")) {
    const auto a = db::attempts(w.conn(), it.item_id);
    ASSERT_EQ(a.size(), 2u);
    first_failures.insert(a[0].failures_json);
  }
  EXPECT_EQ(db::cached_response_count(w.conn(), "truncated"), (r.items + 1) / 3);
  const std::string all = [&] {
    std::string s;
    for (const auto& f : first_failures) s += f + "\n";
    return s;
  }();
  EXPECT_NE(all.find("not a JSON object"), std::string::npos) << all;
  EXPECT_NE(all.find("cut off"), std::string::npos) << all;
  EXPECT_NE(all.find("field 'ego_view' is a number, expected a string"), std::string::npos) << all;
}

TEST(Drafting, ServerFaultsAreRetriedAndNothingIsLost) {
  const fs::path dbp = rule_db("faults");
  // Every request meets each fault once, in this order, before it is answered.
  std::mutex m;
  std::map<std::string, int> tries;
  ModelServer server([&](const Seen& s) {
    Reply r;
    int k = 0;
    {
      std::lock_guard<std::mutex> l(m);
      k = tries[s.text]++;
    }
    switch (k) {
      case 0: r.status = 429; r.body = R"({"error":{"message":"rate limited","type":"RateLimit","code":429}})"; break;
      case 1: r.status = 503; r.body = R"({"object":"error","message":"engine overloaded","code":503})"; break;
      case 2: r.drop = true; break;
      case 3: r.status = 200; r.body = "{not json"; break;
      default: break;
    }
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2, covlm::Layer::L4};
  o.client.max_retries = 8;
  o.client.max_bad_response_retries = 4;
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.no_draft, 0);
  EXPECT_EQ(r.drafted, r.items);
  EXPECT_EQ(r.passed, r.items);
  EXPECT_EQ(server.requests(), 5 * r.items);
  for (const auto& [text, n] : tries) EXPECT_EQ(n, 5);
  db::WorkDb w(dbp);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM request_cache WHERE status = 'ok' AND attempts = 5"), r.items);
}

TEST(Drafting, ContextLengthErrorIsRecordedNotRetriedAndARerunTakesItUp) {
  const fs::path dbp = rule_db("context");
  ModelServer server([](const Seen& s) {
    Reply r;
    if (s.schema == "covlm_l4_rationale") {
      r.status = 400;
      r.body = R"({"object":"error","message":"This model's maximum context length is 8192 tokens. However, you requested 9000 tokens.","type":"BadRequestError","code":400})";
    }
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2, covlm::Layer::L4};
  const DraftReport r = run_drafts(o);
  db::WorkDb w(dbp);
  const int64_t cp = count(w, "SELECT COUNT(*) FROM frames WHERE complete_horizon = 1");
  EXPECT_EQ(r.no_draft, cp);
  EXPECT_EQ(r.drafted, r.items - cp);
  int l4_requests = 0;
  for (const auto& s : server.seen()) l4_requests += s.schema == "covlm_l4_rationale";
  EXPECT_EQ(l4_requests, cp);  // a 400 is not retried
  const auto l4 = db::items(w.conn(), "L4");
  ASSERT_FALSE(l4.empty());
  const auto a = db::attempts(w.conn(), l4[0].item_id);
  ASSERT_EQ(a.size(), 1u);
  EXPECT_EQ(a[0].status, "http_error");
  EXPECT_NE(a[0].failures_json.find("maximum context length"), std::string::npos);

  server.set_script({});
  const DraftReport again = run_drafts(o);
  EXPECT_EQ(again.drafted, cp);
  EXPECT_EQ(again.already_drafted, r.items - cp);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions v JOIN items i USING(item_id) WHERE layer = 'L4'"), cp);
}

TEST(Drafting, OfflineDrafterIsDeterministicPassesTheChecksAndSaysSo) {
  const fs::path a = rule_db("offline-a"), b = rule_db("offline-b");
  DraftOptions o;
  o.drafter = "offline";
  o.log = nullptr;
  o.work_db = a;
  const DraftReport r = run_drafts(o);
  o.work_db = b;
  run_drafts(o);
  EXPECT_EQ(r.drafted, r.items);
  EXPECT_EQ(r.passed, r.items);
  EXPECT_EQ(r.requests_sent, 0);
  db::WorkDb wa(a), wb(b);
  const auto va = db::current_versions(wa.conn()), vb = db::current_versions(wb.conn());
  ASSERT_EQ(va.size(), vb.size());
  for (size_t i = 0; i < va.size(); ++i) {
    EXPECT_EQ(va[i].content_json, vb[i].content_json);
    EXPECT_EQ(va[i].drafter, "offline");
    EXPECT_EQ(va[i].origin, "offline");
  }
  EXPECT_EQ(wa.meta("drafter"), "offline");
  // The L4 rationales name critical objects with their released ids and the role.
  const auto l4 = db::current_versions(wa.conn(), "L4");
  ASSERT_FALSE(l4.empty());
  const json j = json::parse(l4[0].content_json);
  EXPECT_TRUE(j.contains("trajectory_grounded_infra_role"));
  // The checks stage agrees with what drafting recorded.
  const CheckStageReport c = run_check_stage(o);
  EXPECT_EQ(c.versions, r.items);
  EXPECT_EQ(c.changed, 0);
}

TEST(Drafting, ChecksStageFlagsAnEditedVersion) {
  const fs::path dbp = rule_db("recheck");
  DraftOptions o;
  o.drafter = "offline";
  o.log = nullptr;
  o.work_db = dbp;
  run_drafts(o);
  db::WorkDb w(dbp);
  const std::string id = db::item_id_for(w.frames()[0].sample_id, "L2");
  w.conn().exec("UPDATE item_versions SET content = json_set(content, '$.ego_view', '[E99] ahead. Command: STOP') "
                "WHERE item_id = '" + id + "'");
  const CheckStageReport c = run_check_stage(o);
  EXPECT_EQ(c.changed, 1);
  const auto v = db::current_version(w.conn(), id);
  EXPECT_EQ(v->draft_status, "failed_checks");
}

TEST(Drafting, KilledRunResumesWithNoDuplicateAndNoLostDraft) {
  const fs::path dbp = rule_db("kill");
  ModelServer server([](const Seen&) {
    std::this_thread::sleep_for(10ms);
    return Reply{};
  });
  const fs::path log = dbp.parent_path() / "log.txt";
  const std::vector<std::string> args = {"build", "--work", dbp.string(), "--spd", tree_root().string(),
                                         "--stages", "drafts", "--drafter", "http", "--vlm-url", server.url(),
                                         "--model", "m", "--max-in-flight", "4", "--image-budget", "131072"};
  const pid_t pid = spawn_covlm(args, log);
  while (server.requests() < 60) std::this_thread::sleep_for(2ms);
  kill(pid, SIGKILL);
  EXPECT_EQ(wait_exit(pid), 128 + SIGKILL);
  const int before = server.requests();
  int64_t kept = 0, answers_committed = 0;
  {
    db::WorkDb w(dbp);
    kept = count(w, "SELECT COUNT(*) FROM item_versions");
    answers_committed = count(w, "SELECT COUNT(*) FROM request_cache");
  }
  // Answers the server gave that the killed run had not committed: those in flight, and those a
  // poll turn had handed over but the loop had not stored yet.
  const int64_t uncommitted = before - answers_committed;
  EXPECT_LE(uncommitted, 8);
  EXPECT_GT(kept, 10);
  EXPECT_EQ(wait_exit(spawn_covlm(args, log)), 0) << slurp(log);
  db::WorkDb w(dbp);
  const int64_t items = count(w, "SELECT COUNT(*) FROM items");
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), items);
  EXPECT_EQ(count(w, "SELECT COUNT(DISTINCT item_id) FROM item_versions"), items);
  // What was answered and committed before the kill is never asked again: only the answers it
  // had not committed are asked for a second time.
  std::map<std::string, int> asked;
  for (const auto& s : server.seen()) ++asked[s.body_sha256];
  int repeated = 0;
  for (const auto& [text, n] : asked) repeated += n - 1;
  EXPECT_LE(repeated, uncommitted);
  EXPECT_GT(server.requests(), before);
}

TEST(Drafting, ApiKeyNeverReachesLogsDatabaseOrOutputs) {
  const fs::path dbp = rule_db("key");
  const std::string secret = "sk-covlm-test-7f3a9b1c";
  // The server rejects its first request quoting the header it got, as some proxies do.
  std::atomic<bool> failed_once{false};
  ModelServer server([&](const Seen& s) {
    Reply r;
    if (!failed_once.exchange(true)) {
      r.status = 503;
      r.body = json{{"error", {{"message", "upstream rejected " + s.auth}, {"code", 503}}}}.dump();
    }
    return r;
  });
  const fs::path log = dbp.parent_path() / "log.txt";
  const std::vector<std::string> args = {"build", "--work", dbp.string(), "--spd", tree_root().string(),
                                         "--stages", "drafts,checks", "--drafter", "http", "--vlm-url", server.url(),
                                         "--model", "m", "--api-key-env", "COVLM_TEST_API_KEY", "--layers", "L2",
                                         "--retries", "2"};
  EXPECT_EQ(wait_exit(spawn_covlm(args, log, secret)), 0) << slurp(log);
  bool sent = false;
  for (const auto& s : server.seen()) sent |= s.auth == "Bearer " + secret;
  EXPECT_TRUE(sent);  // the key did reach the server
  EXPECT_NE(slurp(log).find("upstream rejected"), std::string::npos);  // the failure was logged...
  EXPECT_EQ(slurp(log).find(secret), std::string::npos);                // ...without the key
  for (const auto& e : fs::directory_iterator(dbp.parent_path()))
    EXPECT_EQ(slurp(e.path()).find(secret), std::string::npos) << e.path();
}

}  // namespace
}  // namespace covlm
