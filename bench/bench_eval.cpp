// `covlm eval run` against a loopback model that answers every question right after --delay-ms
// (tests/loopback_eval_model.h), --in-flight requests at a time: CDQA and CP on a release from
// scratch (bundles per second against the ideal, in_flight / delay), image encodings per image
// the run shows, and what a resume costs (the same run again with every answer stored, and a
// run killed half way through: only the rest is asked). One line per figure.
//
//   ./build/bench_eval --release sample/release --spd sample/V2X-Seq-SPD
//
// With --serve PORT it only plays the model on 127.0.0.1:PORT until killed, for trying
// `covlm eval run --vlm-url http://127.0.0.1:PORT` by hand (--garbage-pct, --name: a worse model).
#include "eval/run/eval_run.h"
#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"
#include "tests/loopback_eval_model.h"
#include "tests/loopback_listen.h"
#include "tests/loopback_prefix_cache.h"

#include <CLI/CLI.hpp>
#include <httplib.h>
#include <simdjson.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <vector>
#include <nlohmann/json.hpp>
#include <thread>

namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

class LoopbackModel {
 public:
  LoopbackModel(const covlm::testing::EvalOracle& oracle, int delay_ms, int port, double garbage_pct, std::string name,
                size_t cache_keys = 64, int cold_ms = 0)
      : oracle_(oracle), delay_ms_(delay_ms), garbage_pct_(garbage_pct), name_(std::move(name)), cache_(cache_keys, cold_ms) {
    server_.new_task_queue = [] { return new httplib::ThreadPool(96); };
    server_.set_tcp_nodelay(true);
    server_.Get("/v1/models", [this](const httplib::Request&, httplib::Response& res) {
      res.set_content(json{{"object", "list"}, {"data", {{{"id", name_}, {"object", "model"}}}}}.dump(), "application/json");
    });
    server_.Post("/v1/chat/completions", [this](const httplib::Request& req, httplib::Response& res,
                                                 const httplib::ContentReader& read) {
      // The body into one buffer sized from its length (with simdjson's padding): httplib's own
      // reading grows a string 4 kB at a time, and those copies, on the cores the client
      // shares, were the stand-in's largest cost.
      std::string request_body;
      const std::string length = req.get_header_value("Content-Length");
      request_body.reserve((length.empty() ? 0 : std::stoull(length)) + simdjson::SIMDJSON_PADDING);
      read([&](const char* data, size_t n) {
        request_body.append(data, n);
        return true;
      });
      const auto t0 = Clock::now();
      ++requests_;
      // simdjson: a CDQA body is two data URLs of a few hundred kB; parsing them with a slower
      // parser would make the loopback server, not the client, the thing measured.
      // An image is decoded and hashed only when the answer needs it (a CP prompt's first): the
      // stand-in's work shares the cores with the client measured.
      std::string text;
      std::vector<std::string_view> images;  // the data URLs' base64, in the parser's document
      {
        thread_local simdjson::dom::parser parser;
        simdjson::dom::element body;
        if (!parser.parse(request_body).get(body)) {
          simdjson::dom::array content;
          if (!body["messages"].at(0)["content"].get_array().get(content))
            for (simdjson::dom::element p : content) {
              std::string_view type, value;
              if (p["type"].get_string().get(type)) continue;
              if (type == "text" && !p["text"].get_string().get(value)) text += std::string(value) + "\n";
              if (type == "image_url" && !p["image_url"]["url"].get_string().get(value))
                images.emplace_back(value.substr(value.find(',') + 1));
            }
        }
      }
      auto image_sha = [&](size_t k) -> std::optional<std::string> {
        if (k >= images.size()) return std::nullopt;
        const auto bytes = covlm::vlm::base64_decode(images[k]);
        return bytes ? covlm::sha256_hex(*bytes) : "";
      };
      // A fixed share of the prompts (by their content) gets a useless answer.
      bool garbage = false;
      if (garbage_pct_ > 0) {
        const std::string h = covlm::sha256_hex(text + (images.empty() ? "" : *image_sha(images.size() - 1)));
        garbage = static_cast<double>(std::stoul(h.substr(0, 4), nullptr, 16) % 10000) < garbage_pct_ * 100;
      }
      const std::string content = garbage ? "I cannot tell from these images." : oracle_.answer(text, [&] { return image_sha(0); });
      // The answer takes delay_ms from arrival (and a prefill's cost when the prefix is not in
      // the simulated cache), whatever the decoding above cost.
      std::this_thread::sleep_until(t0 + std::chrono::milliseconds(delay_ms_ + cache_.arrive(request_body)));
      res.set_content(json{{"id", "x"},
                           {"object", "chat.completion"},
                           {"model", name_},
                           {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", content}}},
                                         {"finish_reason", "stop"}}}},
                           {"usage", {{"prompt_tokens", 1000}, {"completion_tokens", 80}}}}
                          .dump(),
                      // With a parameter the type is one cpp-httplib does not compress: vLLM
                      // never compresses, and brotli on the shared cores was a cost of the
                      // stand-in server charged to the client.
                      "application/json; charset=utf-8");
    });
    port_ = covlm::testing::bind_loopback(server_, port);
    if (port_ < 0) throw std::runtime_error("cannot listen on 127.0.0.1:" + std::to_string(port));
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~LoopbackModel() {
    server_.stop();
    thread_.join();
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  int requests() const { return requests_; }
  const covlm::testing::PrefixCacheSim& cache() const { return cache_; }

 private:
  const covlm::testing::EvalOracle& oracle_;
  int delay_ms_;
  double garbage_pct_;
  std::string name_;
  covlm::testing::PrefixCacheSim cache_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<int> requests_{0};
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"covlm eval run against a loopback model"};
  fs::path release, spd, keep;
  int delay_ms = 200, in_flight = 32, serve = 0, encode_threads = 0, n_endpoints = 1, cache_keys = 64, cold_ms = 0;
  bool no_affinity = false;
  double garbage_pct = 0;
  std::string served_name = "loopback-perfect";
  app.add_option("--release", release, "a release (covlm export)")->required()->check(CLI::ExistingDirectory);
  app.add_option("--spd", spd, "its V2X-Seq-SPD root (the CP images)")->required()->check(CLI::ExistingDirectory);
  app.add_option("--delay-ms", delay_ms, "server time per answer")->capture_default_str();
  app.add_option("--in-flight", in_flight, "requests in flight")->capture_default_str();
  app.add_option("--encode-threads", encode_threads, "image encoding threads (0: one per core)")->capture_default_str();
  app.add_option("--keep", keep, "keep the run folders here (default: a temporary folder, removed)");
  app.add_option("--serve", serve, "only play the model on this port until killed");
  app.add_option("--garbage-pct", garbage_pct, "with --serve: answer this share of the prompts with garbage");
  app.add_option("--name", served_name, "with --serve: the model name served")->capture_default_str();
  app.add_option("--endpoints", n_endpoints, "loopback servers")->capture_default_str()->check(CLI::Range(1, 64));
  app.add_option("--prefix-cache-keys", cache_keys, "prefixes each server's simulated cache holds")
      ->capture_default_str()->check(CLI::Range(1, 1 << 20));
  app.add_option("--cold-prefill-ms", cold_ms, "extra server time for a prefix not in its cache")->capture_default_str();
  app.add_flag("--no-affinity", no_affinity, "send each request to the least busy server (the client's prefix_affinity off)");
  CLI11_PARSE(app, argc, argv);
  try {
    const covlm::testing::EvalOracle oracle(release, spd);
    LoopbackModel model(oracle, delay_ms, serve, serve > 0 ? garbage_pct : 0.0, serve > 0 ? served_name : "loopback-perfect",
                        static_cast<size_t>(cache_keys), cold_ms);
    std::vector<std::unique_ptr<LoopbackModel>> more;  // --endpoints beyond the first
    for (int e = 1; e < n_endpoints && serve == 0; ++e)
      more.push_back(std::make_unique<LoopbackModel>(oracle, delay_ms, 0, 0.0, "loopback-perfect",
                                                     static_cast<size_t>(cache_keys), cold_ms));
    if (serve > 0) {
      std::printf("loopback model %s on %s (%d ms per answer, %.0f %% garbage); Ctrl-C stops it\n", served_name.c_str(),
                  model.url().c_str(), delay_ms, garbage_pct);
      std::fflush(stdout);
      while (true) std::this_thread::sleep_for(std::chrono::seconds(60));
    }
    const fs::path root = keep.empty() ? fs::temp_directory_path() / ("covlm-bench-eval-" + std::to_string(getpid())) : keep;
    fs::create_directories(root);
    auto options = [&](covlm::evalrun::Task task, const std::string& name) {
      covlm::evalrun::RunOptions o;
      o.release = release;
      o.spd_root = spd;
      o.task = task;
      o.out = root / name;
      fs::remove_all(o.out);
      o.client.base_urls = {model.url()};
      for (const auto& m : more) o.client.base_urls.push_back(m->url());
      o.client.prefix_affinity = !no_affinity;
      o.client.model = "loopback-perfect";
      o.client.max_in_flight = in_flight;
      o.client.total_timeout_s = 60;
      o.encode_threads = encode_threads;
      o.log = nullptr;
      return o;
    };
    const double ideal_rate = in_flight * 1000.0 / delay_ms;
    int64_t cdqa_requests = 0;
    for (const auto task : {covlm::evalrun::Task::Cdqa, covlm::evalrun::Task::Cp}) {
      const std::string name = covlm::evalrun::task_name(task);
      const auto o = options(task, name);
      auto server_counts = [&] {
        std::pair<int64_t, int64_t> c{model.cache().requests(), model.cache().prefills()};
        for (const auto& m : more) {
          c.first += m->cache().requests();
          c.second += m->cache().prefills();
        }
        return c;
      };
      const auto sim0 = server_counts();
      const auto t0 = Clock::now();
      const auto r = covlm::evalrun::run_model_eval(o);
      if (task == covlm::evalrun::Task::Cdqa) cdqa_requests = r.requests;
      const double s = std::chrono::duration<double>(Clock::now() - t0).count();
      // The ideal: full waves of in_flight answers, each delay_ms, nothing else.
      const double ideal_s = std::ceil(static_cast<double>(r.sent) / in_flight) * delay_ms / 1000.0;
      std::printf("%s: %lld requests (%lld failed) in %.2f s: %.1f bundles/s; ideal %.1f/s (%.2f s): %.1f %% of ideal\n",
                  name.c_str(), static_cast<long long>(r.sent), static_cast<long long>(r.failed), s, static_cast<double>(r.sent) / s, ideal_rate,
                  ideal_s, 100.0 * ideal_s / s);
      // The same without the run's fixed start and its scoring, which weigh on a small release.
      std::printf("%s: asking alone %.2f s of the run's %.2f s: %.1f %% of ideal\n", name.c_str(), r.asking_seconds,
                  r.seconds, r.asking_seconds > 0 ? 100.0 * ideal_s / r.asking_seconds : 0.0);
      // Each (file, budget) once: sent as it is or encoded; black frames count one encoding per size.
      std::printf("%s: %zu images shown (file, budget): %zu sent as they are, %zu encodings: %.2f per image\n",
                  name.c_str(), r.source_images, r.images_sent_as_is, r.image_encodings,
                  r.source_images ? static_cast<double>(r.images_sent_as_is + r.image_encodings) /
                                        static_cast<double>(r.source_images)
                                  : 0.0);
      // Prefills per frame (a frame's requests share its first image): as the client counts
      // them and as the servers' simulated caches do.
      {
        const auto sim = server_counts();
        const int64_t sim_requests = sim.first - sim0.first, sim_prefills = sim.second - sim0.second;
        int64_t prefills = 0;
        for (const auto& p : r.prefix) prefills += p.prefills;
        const double frames = static_cast<double>(r.sent) / 4.0;  // four conditions or controls per frame
        std::printf("%s: prefix: endpoints=%d affinity=%s cold_prefill_ms=%d: %lld prefills, %.2f per frame, %.1f %% warm; "
                    "servers: %lld prefills, %.2f per frame, %.1f %% warm\n",
                    name.c_str(), n_endpoints, no_affinity ? "off" : "on", cold_ms, static_cast<long long>(prefills),
                    frames > 0 ? static_cast<double>(prefills) / frames : 0.0, 100.0 * covlm::vlm::warm_share(r.prefix),
                    static_cast<long long>(sim_prefills), frames > 0 ? static_cast<double>(sim_prefills) / frames : 0.0,
                    sim_requests > 0 ? 100.0 * static_cast<double>(sim_requests - sim_prefills) / static_cast<double>(sim_requests)
                                     : 0.0);
      }
      const json& valid = r.scores["conditions"]["valid"];
      if (task == covlm::evalrun::Task::Cdqa)
        std::printf("%s: valid Overall %.1f %% (the model is perfect: 100 expected)\n", name.c_str(),
                    valid["groups"]["overall"].value("acc_pct", -1.0));
      else
        std::printf("%s: valid FDE %.3f m, Parse %.1f %% (the model is perfect: 0 and 100 expected)\n", name.c_str(),
                    valid.value("fde_m", -1.0), valid.value("parse_pct", -1.0));
      const auto t1 = Clock::now();
      const auto again = covlm::evalrun::run_model_eval(o);
      const double rs = std::chrono::duration<double>(Clock::now() - t1).count();
      std::printf("%s: resume with every answer stored: %lld sent, %lld stored, %.3f s (%.2f ms per stored answer)\n",
                  name.c_str(), static_cast<long long>(again.sent), static_cast<long long>(again.stored), rs,
                  again.stored ? 1000.0 * rs / static_cast<double>(again.stored) : 0.0);
    }
    // A run stopped half way (--limit) and resumed: the second half only.
    auto half = options(covlm::evalrun::Task::Cdqa, "cdqa-half");
    half.limit = cdqa_requests / 4 / 2;  // four conditions per frame
    covlm::evalrun::run_model_eval(half);
    half.limit = 0;
    auto seen = [&] {
      int n = model.requests();
      for (const auto& m : more) n += m->requests();
      return n;
    };
    const int before = seen();
    const auto t2 = Clock::now();
    const auto rest = covlm::evalrun::run_model_eval(half);
    const double hs = std::chrono::duration<double>(Clock::now() - t2).count();
    std::printf("cdqa: resume after half the frames: %lld stored, %lld sent (server saw %d), %.2f s\n",
                static_cast<long long>(rest.stored), static_cast<long long>(rest.sent), seen() - before, hs);
    if (keep.empty()) fs::remove_all(root);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_eval: %s\n", e.what());
    return 1;
  }
  return 0;
}
