// The drafts stage against a loopback server that plays the model: drafts every layer of a
// built work database over HTTP, then again from the cache, and prints the figures (items,
// requests, re-asks, throughput, image encodings). The server answers after --delay-ms, so the
// run shows whether drafting keeps the configured number of requests in flight.
//
// With --malformed-pct and --fault-pct a share of the answers is not JSON, or a 503 / a dropped
// connection; the last figure is the wall time to give up against a port nothing listens on.
// The model answers in the form each question asks (tests/loopback_answers.h), so re-asks come
// from rule-computed answers it gets wrong first and from the malformed answers.
//
// With --endpoints N there are N servers, each with a simulated prefix cache
// (tests/loopback_prefix_cache.h: --prefix-cache-keys prefixes, --cold-prefill-ms more for one
// it does not hold); the prefix line gives the image prefills per frame as the client counts
// them and as the servers do, and the warm share (--no-affinity: the least-busy choice alone).
//
//   ./build/bench_drafts --work sample/work.db --spd sample/V2X-Seq-SPD
//   ./build/bench_drafts --work sample/work.db --spd sample/V2X-Seq-SPD --endpoints 4 --fault-pct 0
// The work database is copied; the original is not touched.
#include "builder/drafts/drafting.h"
#include "db/work_db.h"
#include "tests/loopback_answers.h"
#include "tests/loopback_listen.h"
#include "tests/loopback_prefix_cache.h"

#include <CLI/CLI.hpp>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <vector>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// Which requests misbehave: a fixed share, picked by arrival number so runs compare.
bool picked(int64_t n, double pct, uint64_t salt) {
  uint64_t z = static_cast<uint64_t>(n) * 0x9e3779b97f4a7c15ULL + salt;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return static_cast<double>((z ^ (z >> 31)) % 10000) < pct * 100.0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Drafting over HTTP against a loopback model server"};
  fs::path work, spd;
  int delay_ms = 200, in_flight = 32, n_endpoints = 1, cache_keys = 64, cold_ms = 100;
  bool no_affinity = false;
  int64_t budget = 262144;
  double malformed_pct = 5, fault_pct = 5, give_up_after = 20;
  app.add_option("--work", work, "a work database with the rule stages built")->required()->check(CLI::ExistingFile);
  app.add_option("--spd", spd, "its V2X-Seq-SPD root (for the images)")->required()->check(CLI::ExistingDirectory);
  app.add_option("--delay-ms", delay_ms, "server time per answer")->capture_default_str();
  app.add_option("--in-flight", in_flight, "requests in flight")->capture_default_str();
  app.add_option("--image-budget", budget, "pixels per image")->capture_default_str();
  app.add_option("--malformed-pct", malformed_pct, "answers that are not JSON, percent")->capture_default_str();
  app.add_option("--fault-pct", fault_pct, "answers that are a 503 or a dropped connection, percent")->capture_default_str();
  app.add_option("--give-up-after", give_up_after, "seconds, for the closed-port run")->capture_default_str();
  app.add_option("--endpoints", n_endpoints, "loopback servers")->capture_default_str()->check(CLI::Range(1, 64));
  app.add_option("--prefix-cache-keys", cache_keys, "prefixes each server's simulated cache holds")
      ->capture_default_str()->check(CLI::Range(1, 1 << 20));
  app.add_option("--cold-prefill-ms", cold_ms, "extra server time for a prefix not in its cache")->capture_default_str();
  app.add_flag("--no-affinity", no_affinity, "send each request to the least busy server (the client's prefix_affinity off)");
  CLI11_PARSE(app, argc, argv);

  const fs::path copy = fs::temp_directory_path() / ("covlm-bench-drafts-" + std::to_string(getpid()) + ".db");
  fs::copy_file(work, copy, fs::copy_options::overwrite_existing);
  {
    covlm::db::WorkDb w(copy);  // drop earlier drafts so every item is drafted here
    w.conn().exec("DELETE FROM item_versions; DELETE FROM draft_attempts; DELETE FROM request_cache;");
  }

  // --endpoints servers, each with its own simulated prefix cache; the fault and malformed
  // shares are picked by the arrival number over all of them.
  std::atomic<int64_t> answered{0}, arrivals{0}, malformed{0}, faults{0};
  struct Endpoint {
    httplib::Server server;
    covlm::testing::PrefixCacheSim cache;
    std::thread thread;
    int port = 0;
    Endpoint(size_t keys, int cold_ms) : cache(keys, cold_ms) {}
  };
  std::vector<std::unique_ptr<Endpoint>> endpoints;
  for (int e = 0; e < n_endpoints; ++e) {
    endpoints.push_back(std::make_unique<Endpoint>(static_cast<size_t>(cache_keys), cold_ms));
    Endpoint& ep = *endpoints.back();
    httplib::Server& server = ep.server;
    server.new_task_queue = [] { return new httplib::ThreadPool(96); };
    server.set_tcp_nodelay(true);
    server.Post("/v1/chat/completions", [&, sim = &ep.cache](const httplib::Request& req, httplib::Response& res) {
      const int64_t n = arrivals++;
      std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms + sim->arrive(req.body)));
      if (picked(n, fault_pct, 1)) {
        ++faults;
        if (n % 2 == 0) {
          res.status = 503;
          res.set_content(R"({"object":"error","message":"engine overloaded","code":503})", "application/json");
        } else {
          // Promise a long body, send a piece, give up: the connection closes mid-response.
          res.set_content_provider(1000, "application/json", [](size_t, size_t, httplib::DataSink& sink) {
            sink.write("{\"choices\":[", 12);
            return false;
          });
        }
        return;
      }
      const json body = json::parse(req.body);
      std::string text;
      for (const auto& p : body["messages"][0]["content"])
        if (p.value("type", "") == "text") text += p.value("text", "") + "\n";
      std::string content = covlm::testing::loopback_answer(body["response_format"]["json_schema"].value("name", ""), text);
      if (picked(n, malformed_pct, 2)) {
        ++malformed;
        content = "Sure! " + content.substr(0, content.size() / 2);
      }
      res.set_content(json{{"model", "loopback-qwen3-vl"},
                           {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", content}}},
                                         {"finish_reason", "stop"}}}},
                           {"usage", {{"prompt_tokens", 1000}, {"completion_tokens", 80}}}}
                          .dump(),
                      "application/json; charset=utf-8");
      ++answered;
    });
    server.Get("/v1/models", [](const httplib::Request&, httplib::Response& res) {
      res.set_content(R"({"object":"list","data":[{"id":"Qwen/Qwen3-VL-32B-Instruct","object":"model"}]})", "application/json");
    });
    ep.port = covlm::testing::bind_loopback(server);
    if (ep.port <= 0) throw std::runtime_error("cannot listen on 127.0.0.1");
    ep.thread = std::thread([&server] { server.listen_after_bind(); });
    while (!server.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }

  covlm::DraftOptions o;
  o.spd_root = spd;
  o.work_db = copy;
  o.drafter = "http";
  o.client.base_urls.clear();
  for (const auto& ep : endpoints) o.client.base_urls.push_back("http://127.0.0.1:" + std::to_string(ep->port));
  o.client.prefix_affinity = !no_affinity;
  o.client.model = "Qwen/Qwen3-VL-32B-Instruct";
  o.client.max_in_flight = in_flight;
  o.client.backoff_base_s = 0.05;  // the faults are one-offs: retry soon
  o.client.max_retries = 8;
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
  // Server-side arrivals count every HTTP attempt, the retries of faults included.
  const double arrival_rps = static_cast<double>(arrivals) / a.seconds;
  std::printf("drafts  faults  malformed_pct=%.1f  fault_pct=%.1f  http_attempts=%lld  malformed=%lld  faults=%lld  "
              "no_draft=%lld  attempt_rps=%.1f  attempt_ratio=%.1f%%\n",
              malformed_pct, fault_pct, static_cast<long long>(arrivals.load()), static_cast<long long>(malformed.load()),
              static_cast<long long>(faults.load()), static_cast<long long>(a.no_draft), arrival_rps,
              100.0 * arrival_rps / ideal);
  // Prefills per frame: the client's count (affinity keys first seen on a server) and the
  // servers' (prefixes not in their simulated caches).
  {
    const auto frames = static_cast<double>(covlm::db::WorkDb(copy).frames().size());
    int64_t prefills = 0, sim_requests = 0, sim_prefills = 0;
    for (const auto& p : a.prefix) prefills += p.prefills;
    for (const auto& ep : endpoints) {
      sim_requests += ep->cache.requests();
      sim_prefills += ep->cache.prefills();
    }
    std::printf("drafts  prefix  endpoints=%d  affinity=%s  frames=%.0f  cache_keys=%d  cold_prefill_ms=%d  "
                "prefills=%lld  prefills_per_frame=%.2f  warm=%.1f%%  server_prefills=%lld  server_prefills_per_frame=%.2f  "
                "server_warm=%.1f%%\n",
                n_endpoints, no_affinity ? "off" : "on", frames, cache_keys, cold_ms, static_cast<long long>(prefills),
                frames > 0 ? static_cast<double>(prefills) / frames : 0.0, 100.0 * covlm::vlm::warm_share(a.prefix),
                static_cast<long long>(sim_prefills), frames > 0 ? static_cast<double>(sim_prefills) / frames : 0.0,
                sim_requests > 0 ? 100.0 * static_cast<double>(sim_requests - sim_prefills) / static_cast<double>(sim_requests) : 0.0);
    std::printf("%s\n", covlm::vlm::describe_prefix(a.prefix).c_str());
  }
  {
    covlm::db::WorkDb w(copy);
    w.conn().exec("DELETE FROM item_versions; DELETE FROM draft_attempts;");
  }
  const int64_t before = answered;
  const covlm::DraftReport b = covlm::run_drafts(o);
  std::printf("drafts  replay  drafted=%lld  cache_hits=%lld  requests=%lld  server_answers=%lld  seconds=%.2f\n",
              static_cast<long long>(b.drafted), static_cast<long long>(b.cache_hits),
              static_cast<long long>(b.requests_sent), static_cast<long long>(answered - before), b.seconds);
  for (auto& ep : endpoints) {
    ep->server.stop();
    ep->thread.join();
  }

  // A port nothing listens on, default retry settings: how long until the run gives up.
  {
    covlm::db::WorkDb w(copy);
    w.conn().exec("DELETE FROM item_versions; DELETE FROM draft_attempts; DELETE FROM request_cache;");
  }
  int closed_port = 0;
  {
    httplib::Server probe;
    closed_port = probe.bind_to_any_port("127.0.0.1");
  }
  covlm::DraftOptions c = o;
  c.client = covlm::vlm::ClientConfig{};
  c.client.base_urls = {"http://127.0.0.1:" + std::to_string(closed_port)};
  c.client.model = o.client.model;
  c.client.max_in_flight = in_flight;
  c.client.give_up_after_s = give_up_after;
  c.preflight = false;
  const covlm::DraftReport g = covlm::run_drafts(c);
  std::printf("drafts  closed_port  give_up_after=%.0f  seconds=%.2f  within_bound=%s  no_draft=%lld  not_started=%lld\n",
              give_up_after, g.seconds, g.seconds <= give_up_after + 10 ? "yes" : "no",
              static_cast<long long>(g.no_draft), static_cast<long long>(g.not_started));
  fs::remove(copy);
  for (const char* ext : {"-wal", "-shm"}) fs::remove(copy.string() + ext);
  return 0;
}
