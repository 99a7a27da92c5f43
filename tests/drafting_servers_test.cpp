// Drafting against servers that fail: a persistent 503, a closed port, a server that answers
// too slowly, one that does not serve the model, answers cut at max_tokens; and the request
// options (temperature, extra body fields, User-Agent). Each run is bounded by a small
// --give-up-after, and each ends with a rerun against a good server that finishes the job with
// no duplicate.
#include "builder/vlm/preflight.h"
#include "covlm/version.h"
#include "db/drafts_db.h"
#include "db/request_cache.h"
#include "tests/dead_port.h"
#include "tests/model_server.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <set>

namespace covlm {
namespace {
using namespace covlm::testing;

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// The first line of `text` that contains `what` ("" when none).
std::string line_with(const std::string& text, const std::string& what) {
  const size_t at = text.find(what);
  if (at == std::string::npos) return "";
  const size_t begin = text.rfind('\n', at);
  const size_t end = text.find('\n', at);
  return text.substr(begin == std::string::npos ? 0 : begin + 1,
                     (end == std::string::npos ? text.size() : end) - (begin == std::string::npos ? 0 : begin + 1));
}

int occurrences(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

std::vector<std::string> build_args(const fs::path& db, const std::string& url, std::vector<std::string> extra = {},
                                    const std::string& layers = "L2") {
  std::vector<std::string> a = {"build", "--work", db.string(), "--spd", tree_root().string(), "--stages", "drafts",
                                "--drafter", "http", "--vlm-url", url, "--model", "m", "--layers", layers,
                                "--image-budget", "131072"};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

// Every L2 item has exactly one version, and the versions are all passed.
void expect_finished_without_duplicates(const fs::path& dbp) {
  db::WorkDb w(dbp);
  const int64_t items = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L2'");
  EXPECT_GT(items, 0);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions v JOIN items i USING(item_id) WHERE i.layer = 'L2'"), items);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions WHERE draft_status = 'passed'"), items);
}

// A run that stopped stored nothing, and a rerun against a good server finishes the job.
void expect_nothing_stored_then_a_good_server_finishes(const fs::path& dbp, const fs::path& log) {
  {
    db::WorkDb w(dbp);
    EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), 0);
  }
  ModelServer good;
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, good.url()), log)), 0) << slurp(log);
  expect_finished_without_duplicates(dbp);
}

TEST(DraftingServers, PersistentServiceUnavailableGivesUpWithinTheBoundAndARerunFinishes) {
  const fs::path dbp = rule_db("servers-503");
  ModelServer server([](const Seen&) {
    Reply r;
    r.status = 503;
    r.body = R"({"object":"error","message":"engine overloaded","code":503})";
    return r;
  });
  const fs::path log = dbp.parent_path() / "log.txt";
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--give-up-after", "2", "--retries", "50"}), log)), 3)
      << slurp(log);
  EXPECT_LT(since(t0), 2 + 6.0);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("drafting stopped early: every server has failed for 2."), std::string::npos) << out;
  EXPECT_NE(out.find("(give-up bound 2 s); last errors: HTTP 503 from " + server.url() + ": engine overloaded"),
            std::string::npos)
      << out;
  // The stopping line names the server once.
  const std::string stopped = line_with(out, "drafting stopped early");
  EXPECT_EQ(occurrences(stopped, server.url()), 1) << stopped;
  // The breaker kept the failing server to a probe at a time: few requests, not a storm.
  EXPECT_LT(server.requests(), 40);
  {
    db::WorkDb w(dbp);
    EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), 0);
  }
  server.set_script({});
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url()), log)), 0) << slurp(log);
  expect_finished_without_duplicates(dbp);
}

TEST(DraftingServers, ClosedPortFailsThePreflightOrGivesUpWithoutIt) {
  const fs::path dbp = rule_db("servers-closed");
  const DeadPort dead;
  const std::string url = dead.base_url();
  const fs::path log = dbp.parent_path() / "log.txt";
  auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, url), log)), 1) << slurp(log);
  EXPECT_LT(since(t0), 5.0);
  EXPECT_NE(slurp(log).find("vlm preflight: GET " + url + "/v1/models: no answer"), std::string::npos) << slurp(log);

  fs::remove(log);
  t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, url, {"--skip-preflight", "--give-up-after", "2"}), log)), 3)
      << slurp(log);
  EXPECT_LT(since(t0), 2 + 6.0);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("drafting stopped early"), std::string::npos) << out;
  EXPECT_NE(out.find("last errors: no HTTP answer from " + url), std::string::npos) << out;
  EXPECT_EQ(occurrences(line_with(out, "drafting stopped early"), url), 1) << out;
  // Nothing was answered: no rate, no ETA, nothing "done"; the attempts are counted.
  const std::string summary = line_with(out, "(stopped)");
  EXPECT_NE(summary.find(" 0 answered"), std::string::npos) << out;
  EXPECT_EQ(summary.find(" 0 attempts"), std::string::npos) << summary;
  EXPECT_NE(summary.find(" not started"), std::string::npos) << summary;
  EXPECT_EQ(out.find("answers/s"), std::string::npos) << out;
  EXPECT_EQ(out.find("ETA"), std::string::npos) << out;
  EXPECT_EQ(out.find("(done)"), std::string::npos) << out;
  expect_nothing_stored_then_a_good_server_finishes(dbp, log);
}

TEST(DraftingServers, ServerSlowerThanTheTimeoutGivesUpAndReportsProgressWhileWaiting) {
  const fs::path dbp = rule_db("servers-slow");
  ModelServer server([](const Seen&) {
    Reply r;
    r.delay_ms = 1500;
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  o.client.total_timeout_s = 0.3;
  o.client.give_up_after_s = 2;
  o.client.max_retries = 50;
  o.client.backoff_base_s = 0.2;
  o.client.cooldown_cap_s = 0.5;
  const fs::path log = dbp.parent_path() / "log.txt";
  FILE* f = std::fopen(log.c_str(), "w");
  o.log = f;
  o.progress_interval_s = 0.5;
  const auto t0 = std::chrono::steady_clock::now();
  const DraftReport r = run_drafts(o);
  std::fclose(f);
  EXPECT_LT(since(t0), 2 + 3.0);
  EXPECT_NE(r.gave_up.find("Timeout"), std::string::npos) << r.gave_up;
  EXPECT_EQ(r.drafted, 0);
  EXPECT_EQ(r.no_draft + r.not_started + r.blocked, r.items);
  const std::string out = slurp(log);
  int lines = 0;
  for (size_t at = out.find("every server failing for"); at != std::string::npos; at = out.find("every server failing for", at + 1))
    ++lines;
  EXPECT_GE(lines, 2) << out;  // the progress line kept coming while nothing was answered
  // The real wait before each retry is what the log says.
  EXPECT_NE(out.find("after waiting"), std::string::npos) << out;

  // Slow but within the timeout: everything arrives.
  server.set_script([](const Seen&) {
    Reply slow;
    slow.delay_ms = 200;
    return slow;
  });
  o.client.total_timeout_s = 10;
  o.log = nullptr;
  const DraftReport again = run_drafts(o);
  EXPECT_TRUE(again.gave_up.empty());
  EXPECT_EQ(again.drafted, r.items);
  expect_finished_without_duplicates(dbp);
}

TEST(DraftingServers, WrongModelNameStopsBeforeAnyRequestAndNamesWhatIsServed) {
  const fs::path dbp = rule_db("servers-model");
  ModelServer server;
  server.set_served({"Qwen/Qwen3-VL-8B-Instruct"});
  const fs::path log = dbp.parent_path() / "log.txt";
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url()), log)), 1) << slurp(log);
  EXPECT_NE(slurp(log).find("does not serve model 'm' (it serves: Qwen/Qwen3-VL-8B-Instruct); check --model"),
            std::string::npos)
      << slurp(log);
  EXPECT_EQ(server.requests(), 0);
  EXPECT_EQ(server.model_lists(), 1);
  // A named API-key variable that is unset stops it too, before anything is sent.
  DraftOptions o = http_options(dbp, server);
  o.client.model = "Qwen/Qwen3-VL-8B-Instruct";
  o.client.api_key_env = "COVLM_TEST_UNSET_KEY";
  unsetenv("COVLM_TEST_UNSET_KEY");
  EXPECT_THROW(run_drafts(o), std::runtime_error);
  EXPECT_EQ(server.requests(), 0);
  server.set_served({"m"});
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url()), log)), 0) << slurp(log);
  expect_finished_without_duplicates(dbp);
}

TEST(DraftingServers, LengthWithCompleteJsonIsKeptAndACutAnswerIsAskedOnceWithMoreTokens) {
  const fs::path dbp = rule_db("servers-length");
  ModelServer server([](const Seen& s) {
    Reply r;
    r.finish_reason = "length";
    if (s.params.value("max_tokens", 0) == 2048) {
      // Odd-numbered frames: cut mid-string; even: complete.
      if (s.text.find("failed the annotation checks") == std::string::npos && s.n % 2 == 1)
        r.content = R"({"ego_view": "A signalised inter)";
    }
    return r;
  });
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  o.max_attempts = 1;
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.passed, r.items);
  EXPECT_EQ(r.truncated_accepted, r.items);  // every kept answer came with finish_reason length
  EXPECT_GT(r.reasks, 0);
  EXPECT_LT(r.reasks, r.items);
  int larger = 0;
  for (const auto& s : server.seen()) larger += s.params.value("max_tokens", 0) == 4096;
  EXPECT_EQ(larger, r.reasks);  // the one re-ask of a cut answer had twice the room
  db::WorkDb w(dbp);
  for (const auto& v : db::current_versions(w.conn(), "L2"))
    EXPECT_EQ(json::parse(v.params_json).value("finish_reason", ""), "length") << v.item_id;

  // Cut again with more room: kept as a failure that says so, and the checks stage agrees.
  const fs::path cut = rule_db("servers-cut");
  server.set_script([](const Seen&) {
    Reply cut_reply;
    cut_reply.finish_reason = "length";
    cut_reply.content = R"({"ego_view": "A signalised inter)";
    return cut_reply;
  });
  o.work_db = cut;
  const DraftReport c = run_drafts(o);
  EXPECT_EQ(c.kept_with_failures, c.items);
  EXPECT_EQ(c.reasks, c.items);  // once each, not up to max_attempts
  db::WorkDb wc(cut);
  const auto v = db::current_versions(wc.conn(), "L2");
  ASSERT_FALSE(v.empty());
  std::string said;
  for (const auto& k : v[0].checks)
    for (const auto& m : k.messages) said += k.check + ": " + m + "\n";
  EXPECT_NE(said.find("schema: the answer was cut off at max_tokens (4096"), std::string::npos) << said;
  EXPECT_EQ(run_check_stage(o).changed, 0);
  server.set_script({});
  EXPECT_EQ(run_drafts(o).drafted, 0);
  EXPECT_EQ(count(wc, "SELECT COUNT(*) FROM item_versions"), c.items);
}

TEST(DraftingServers, TemperatureExtraBodyAndUserAgentReachTheServer) {
  const fs::path dbp = rule_db("servers-options");
  ModelServer server;
  DraftOptions o = http_options(dbp, server);
  o.layers = {covlm::Layer::L2};
  o.client.temperature = 0.7;
  o.client.extra_body = R"({"repetition_penalty": 1.05, "chat_template_kwargs": {"enable_thinking": false}})";
  const DraftReport r = run_drafts(o);
  EXPECT_EQ(r.passed, r.items);
  const auto seen = server.seen();
  ASSERT_FALSE(seen.empty());
  for (const auto& s : seen) {
    EXPECT_EQ(s.params.value("temperature", -1.0), 0.7);
    EXPECT_EQ(s.params.value("repetition_penalty", -1.0), 1.05);
    EXPECT_EQ(s.params.value("chat_template_kwargs", json::object()).value("enable_thinking", true), false);
    EXPECT_EQ(s.user_agent, std::string("covlm/") + kToolkitVersion);
  }
  // Recorded with each draft.
  db::WorkDb w(dbp);
  const json params = json::parse(db::current_versions(w.conn(), "L2")[0].params_json);
  EXPECT_EQ(params.at("extra_body").value("repetition_penalty", -1.0), 1.05);
  EXPECT_EQ(params.value("temperature", -1.0), 0.7);
  // What covlm sets itself cannot be overridden.
  for (const char* bad : {R"({"model": "other"})", R"({"messages": []})", R"([1, 2])", "{not json"}) {
    o.client.extra_body = bad;
    EXPECT_THROW(run_drafts(o), std::invalid_argument) << bad;
  }
  const fs::path log = dbp.parent_path() / "log.txt";
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--extra-body", R"({"model": "x"})"}), log)), 2);
  EXPECT_NE(slurp(log).find("must not set \"model\""), std::string::npos) << slurp(log);
}

// A server that takes the request and then hangs costs --stall-after per attempt, and the
// give-up bound holds as for a dead one (not the ten minutes of --timeout).
TEST(DraftingServers, ServerThatStallsAfterTheHeadersIsBoundedByTheGiveUpBound) {
  const fs::path dbp = rule_db("servers-stall");
  const fs::path log = dbp.parent_path() / "log.txt";
  {
    ModelServer server([](const Seen&) {
      Reply r;
      r.stall_after_headers_ms = 4000;
      return r;
    });
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--stall-after", "0.3", "--give-up-after", "1.5"}), log)), 3)
        << slurp(log);
    EXPECT_LT(since(t0), 1.5 + 2.5);
    const std::string out = slurp(log);
    EXPECT_NE(out.find("no answer for 0.3 s from " + server.url() + " (it stalled after the reply's headers"),
              std::string::npos)
        << out;
    // The time it says is the time it was, within the bound.
    const std::string stopped = line_with(out, "drafting stopped early: every server has failed for ");
    ASSERT_FALSE(stopped.empty()) << out;
    const double said = std::stod(stopped.substr(stopped.find(" for ") + 5));
    EXPECT_GE(said, 1.5) << stopped;
    EXPECT_LT(said, 2.5) << stopped;
    EXPECT_NE(stopped.find("(give-up bound 1.5 s)"), std::string::npos) << stopped;
  }
  expect_nothing_stored_then_a_good_server_finishes(dbp, log);
}

// Mid-body stalls and streamed replies, at the client: each is named for what it is.
TEST(DraftingServers, StallMidBodyAndAStreamedReplyAreNamedForWhatTheyAre) {
  ModelServer server([](const Seen& s) {
    Reply r;
    if (s.text.find("stall") != std::string::npos) r.stall_mid_body_ms = 3000;
    else r.stream = true;
    return r;
  });
  vlm::ClientConfig c;
  c.base_urls = {server.url()};
  c.model = "m";
  c.stall_after_s = 0.2;
  c.max_retries = 0;
  c.max_bad_response_retries = 0;
  vlm::VlmClient client(c);
  vlm::Request stall, stream;
  stall.caller_id = "stall";
  stall.parts = {vlm::text_part("stall")};
  stream.caller_id = "stream";
  stream.parts = {vlm::text_part("stream")};
  const auto t0 = std::chrono::steady_clock::now();
  const auto results = client.run_all({stall, stream});
  EXPECT_LT(since(t0), 2.0);
  EXPECT_EQ(results[0].status, vlm::ResultStatus::TransportError);
  EXPECT_NE(results[0].error.find("no answer for 0.2 s from " + server.url() + " (it stalled after "), std::string::npos)
      << results[0].error;
  EXPECT_NE(results[0].error.find(" bytes of its reply"), std::string::npos) << results[0].error;
  EXPECT_EQ(results[1].status, vlm::ResultStatus::BadResponse);
  EXPECT_NE(results[1].error.find("the server streamed its reply as server-sent events"), std::string::npos)
      << results[1].error;
  // Asking for a stream is refused before anything is sent, with the reason.
  for (const char* bad : {R"({"stream": true})", R"({"n": 2})", R"({"tools": []})"}) {
    vlm::ClientConfig b = c;
    b.extra_body = bad;
    EXPECT_THROW(vlm::VlmClient{b}, std::invalid_argument) << bad;
  }
  EXPECT_EQ(vlm::extra_body_problem(R"({"stream": false, "n": 1})"), "");
  const fs::path dbp = rule_db("servers-stream");
  const fs::path log = dbp.parent_path() / "log.txt";
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--extra-body", R"({"stream": true})"}), log)), 2);
  EXPECT_NE(slurp(log).find("\"stream\": covlm reads one JSON reply per request, not a stream of server-sent events"),
            std::string::npos)
      << slurp(log);
  EXPECT_EQ(server.requests(), 2);
}

// An L2 description that failed its checks is not built on, and a run whose drafts all fail
// says so with its own exit status, everything stored.
TEST(DraftingServers, DraftsThatAllFailTheirChecksExitFiveAndTheirFramesL3IsNotAsked) {
  const fs::path dbp = rule_db("servers-allfail");
  ModelServer server([](const Seen& s) {
    Reply r;
    if (s.schema == "covlm_l2_scene_description") r.content = R"({"ego_view": "", "roadside_view": ""})";
    return r;
  });
  const fs::path log = dbp.parent_path() / "log.txt";
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--max-attempts", "1"}, "L2,L3"), log)), 5) << slurp(log);
  const std::string out = slurp(log);
  db::WorkDb w(dbp);
  const int64_t l2 = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L2'");
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions WHERE draft_status = 'failed_checks'"), l2);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions v JOIN items i USING(item_id) WHERE i.layer = 'L3'"), 0);
  for (const Seen& s : server.seen()) EXPECT_EQ(s.schema, "covlm_l2_scene_description");
  EXPECT_EQ(server.requests(), l2);
  EXPECT_NE(out.find("drafting failed: " + std::to_string(l2) + " of " + std::to_string(l2) +
                     " draft(s) written fail their checks (more than --max-fail-share 0.5)"),
            std::string::npos)
      << out;
  const int64_t l3 = count(w, "SELECT COUNT(*) FROM items WHERE layer = 'L3'");
  EXPECT_NE(out.find(std::to_string(l3) + " L3/L4 item(s) were not asked: their frame's L2 failed its checks"),
            std::string::npos)
      << out;
  // Waiting is not failing: the L3 items are counted as waiting, by reason.
  EXPECT_NE(out.find(std::to_string(l2) + " failed (checks " + std::to_string(l2) + "), " + std::to_string(l3) +
                     " waiting (L2 failed its checks " + std::to_string(l3) + ")"),
            std::string::npos)
      << out;
  DraftReport half;
  half.drafted = 10;
  half.passed = 5;
  half.kept_with_failures = 5;
  EXPECT_FALSE(too_many_failed(half, 0.5));
  EXPECT_TRUE(too_many_failed(half, 0.4));
}

// A refused key stops its server at once, says which option to look at, and asks nothing more.
TEST(DraftingServers, RefusedKeyStopsTheServerAtOnceWithAHintNamingTheKeyOption) {
  const fs::path dbp = rule_db("servers-401");
  ModelServer server([](const Seen&) {
    Reply r;
    r.status = 401;
    r.body = R"({"error": {"message": "Invalid API key", "type": "invalid_request_error"}})";
    return r;
  });
  const fs::path log = dbp.parent_path() / "log.txt";
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--max-in-flight", "1"}), log)), 3) << slurp(log);
  EXPECT_LT(since(t0), 5.0);  // not the 120 s give-up bound
  EXPECT_EQ(server.requests(), 1);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("drafting stopped early: every server refused the request's credentials: HTTP 401 from " +
                     server.url() + ": Invalid API key (no API key was sent: name the variable that holds it with "
                                    "--api-key-env; this server is not asked again)"),
            std::string::npos)
      << out;
  // With a key named: the hint says which variable was refused.
  fs::remove(log);
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--api-key-env", "COVLM_TEST_API_KEY"}), log, "wrong")), 3);
  EXPECT_NE(slurp(log).find("(the key in $COVLM_TEST_API_KEY was refused: check it, or name another variable with "
                            "--api-key-env"),
            std::string::npos)
      << slurp(log);
}

// --limit counts the items asked, not those waiting for their frame's L2.
TEST(DraftingServers, LimitCountsTheItemsAskedNotThoseWaitingForTheirL2) {
  const fs::path dbp = rule_db("servers-limit");
  ModelServer server;
  const fs::path log = dbp.parent_path() / "log.txt";
  EXPECT_EQ(wait_exit(spawn_covlm(build_args(dbp, server.url(), {"--limit", "3"}, "L2,L3"), log)), 0) << slurp(log);
  // Three items asked (a re-ask after a failed check is the same item again).
  int first_attempts = 0;
  for (const Seen& s : server.seen()) first_attempts += s.text.find("failed the annotation checks") == std::string::npos;
  EXPECT_EQ(first_attempts, 3) << slurp(log);
  EXPECT_NE(slurp(log).find("drafts: 3/3 items: 3 passed, 0 failed; requests: "), std::string::npos) << slurp(log);
  db::WorkDb w(dbp);
  EXPECT_EQ(count(w, "SELECT COUNT(*) FROM item_versions"), 3);
}

}  // namespace
}  // namespace covlm
