// The drafts stage against a loopback server that plays the model: drafts every layer of a
// built work database over HTTP, then again from the cache, and prints the figures (items,
// requests, re-asks, throughput, image encodings). The server answers after --delay-ms, so the
// run shows whether drafting keeps the configured number of requests in flight.
//
//   ./build/bench_drafts --work sample/work.db --spd sample/V2X-Seq-SPD
// The work database is copied; the original is not touched.
#include "builder/drafts/drafting.h"
#include "db/work_db.h"

#include <CLI/CLI.hpp>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// A model that answers every schema correctly and, for a rule-computed L3 template, first gives
// a generic answer and then the one the retry prompt quotes: about half the L3 items cost two
// requests, as a real model's disagreements would.
std::string answer_for(const json& body) {
  const std::string schema = body["response_format"]["json_schema"].value("name", "");
  std::string text;
  for (const auto& p : body["messages"][0]["content"])
    if (p.value("type", "") == "text") text += p.value("text", "");
  if (schema == "covlm_l2_scene_description")
    return json{{"ego_view", "A signalised intersection in daylight."},
                {"roadside_view", "The pole camera overlooks the intersection."},
                {"complementary_observations", "The roadside view shows road users beyond the ego's view."}}
        .dump();
  if (schema == "covlm_l4_rationale")
    return json{{"scene_overview", "Clear weather, dry road, moderate traffic."},
                {"critical_objects_v2x", "The nearest road users are tracked from both views."},
                {"decision_reasoning", "The ego keeps a safe gap; the roadside view adds context."},
                {"trajectory_grounded_infra_role", "context_only"}}
        .dump();
  static const std::regex kGive("the records give \"([^\"]*)\"");
  std::smatch m;
  std::string a = "Continue";
  if (std::regex_search(text, m, kGive)) a = m[1];
  return json{{"answer", a}, {"reason", "The records and the images support this answer."}}.dump();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Drafting over HTTP against a loopback model server"};
  fs::path work, spd;
  int delay_ms = 200, in_flight = 32;
  int64_t budget = 262144;
  app.add_option("--work", work, "a work database with the rule stages built")->required()->check(CLI::ExistingFile);
  app.add_option("--spd", spd, "its V2X-Seq-SPD root (for the images)")->required()->check(CLI::ExistingDirectory);
  app.add_option("--delay-ms", delay_ms, "server time per answer")->capture_default_str();
  app.add_option("--in-flight", in_flight, "requests in flight")->capture_default_str();
  app.add_option("--image-budget", budget, "pixels per image")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const fs::path copy = fs::temp_directory_path() / ("covlm-bench-drafts-" + std::to_string(getpid()) + ".db");
  fs::copy_file(work, copy, fs::copy_options::overwrite_existing);
  {
    covlm::db::WorkDb w(copy);  // drop earlier drafts so every item is drafted here
    w.conn().exec("DELETE FROM item_versions; DELETE FROM draft_attempts; DELETE FROM request_cache;");
  }

  httplib::Server server;
  server.new_task_queue = [] { return new httplib::ThreadPool(96); };
  server.set_tcp_nodelay(true);
  std::atomic<int64_t> answered{0};
  server.Post("/v1/chat/completions", [&](const httplib::Request& req, httplib::Response& res) {
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
    const json body = json::parse(req.body);
    res.set_content(json{{"model", "loopback-qwen3-vl"},
                         {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", answer_for(body)}}},
                                       {"finish_reason", "stop"}}}},
                         {"usage", {{"prompt_tokens", 1000}, {"completion_tokens", 80}}}}
                        .dump(),
                    "application/json; charset=utf-8");
    ++answered;
  });
  const int port = server.bind_to_any_port("127.0.0.1");
  std::thread t([&] { server.listen_after_bind(); });
  while (!server.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));

  covlm::DraftOptions o;
  o.spd_root = spd;
  o.work_db = copy;
  o.drafter = "http";
  o.client.base_urls = {"http://127.0.0.1:" + std::to_string(port)};
  o.client.model = "Qwen/Qwen3-VL-32B-Instruct";
  o.client.max_in_flight = in_flight;
  o.image_pixel_budget = budget;
  o.log = nullptr;
  const covlm::DraftReport a = covlm::run_drafts(o);
  const double ideal = 1000.0 * in_flight / delay_ms;
  const double rps = static_cast<double>(a.requests_sent) / a.seconds;
  std::printf("drafts  http  items=%lld  drafted=%lld  passed=%lld  requests=%lld  reasks=%lld  seconds=%.2f  rps=%.1f  "
              "ideal_rps=%.1f  ratio=%.1f%%  image_encodings=%zu\n",
              static_cast<long long>(a.items), static_cast<long long>(a.drafted), static_cast<long long>(a.passed),
              static_cast<long long>(a.requests_sent), static_cast<long long>(a.reasks), a.seconds, rps, ideal,
              100.0 * rps / ideal, a.image_encodings);
  {
    covlm::db::WorkDb w(copy);
    w.conn().exec("DELETE FROM item_versions; DELETE FROM draft_attempts;");
  }
  const int64_t before = answered;
  const covlm::DraftReport b = covlm::run_drafts(o);
  std::printf("drafts  replay  drafted=%lld  cache_hits=%lld  requests=%lld  server_answers=%lld  seconds=%.2f\n",
              static_cast<long long>(b.drafted), static_cast<long long>(b.cache_hits),
              static_cast<long long>(b.requests_sent), static_cast<long long>(answered - before), b.seconds);
  server.stop();
  t.join();
  fs::remove(copy);
  for (const char* ext : {"-wal", "-shm"}) fs::remove(copy.string() + ext);
  return 0;
}
