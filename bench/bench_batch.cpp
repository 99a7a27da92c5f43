// Drafting through batch files on a built work database: per round, export-batch (time, peak
// memory, requests, bytes), an engine played in-process by the loopback model
// (tests/loopback_answers.h: it gets rule-computed answers wrong first, so there are re-asks),
// and import-batch (time, peak memory), until an export has nothing left to ask. Export and
// import each run in a child process, so each peak is its own.
//
//   ./build/bench_batch --work /tmp/paper-b/work.db --shard-size 500
// The work database is copied; the original is not touched. The request and output files go
// under --scratch (default: the temp folder) and are removed round by round.
#include "bench/bench_common.h"
#include "builder/drafts/batch.h"
#include "builder/util/sha256.h"
#include "db/work_db.h"
#include "tests/loopback_answers.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <nlohmann/json.hpp>

namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// Answers every line of a request file as the loopback model; returns the lines.
int64_t answer_file(const fs::path& requests, const fs::path& output) {
  std::ifstream in(requests, std::ios::binary);
  std::ofstream out(output, std::ios::binary);
  int64_t n = 0;
  for (std::string line; std::getline(in, line);) {
    ++n;
    const json j = json::parse(line);
    const json& body = j["body"];
    std::string text;
    for (const auto& p : body["messages"][0]["content"])
      if (p.value("type", "") == "text") text += p.value("text", "") + "\n";
    const std::string schema = body["response_format"]["json_schema"].value("name", "");
    const json completion = {
        {"id", "chatcmpl-" + std::to_string(n)},
        {"object", "chat.completion"},
        {"model", body["model"]},
        {"choices",
         {{{"index", 0},
           {"message", {{"role", "assistant"}, {"content", covlm::testing::loopback_answer(schema, text)}}},
           {"finish_reason", "stop"}}}},
        {"usage", {{"prompt_tokens", 900}, {"completion_tokens", 60}}}};
    out << json{{"id", "batch_req_" + std::to_string(n)},
                {"custom_id", j["custom_id"]},
                {"response", {{"status_code", 200}, {"request_id", "req_" + std::to_string(n)}, {"body", completion}}},
                {"error", nullptr}}
               .dump()
        << "\n";
  }
  return n;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Drafting through batch files: export-batch and import-batch, round by round"};
  fs::path work, spd, scratch = fs::temp_directory_path();
  int64_t shard_size = 500, budget = 1048576;
  int max_rounds = 8;
  app.add_option("--work", work, "a work database with the rule stages built")->required()->check(CLI::ExistingFile);
  app.add_option("--spd", spd, "its V2X-Seq-SPD root (default: the one recorded in it)");
  app.add_option("--shard-size", shard_size, "requests per file")->capture_default_str();
  app.add_option("--image-budget", budget, "pixels per image")->capture_default_str();
  app.add_option("--rounds", max_rounds, "at most this many rounds")->capture_default_str();
  app.add_option("--scratch", scratch, "where the batch files go")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const fs::path dir = scratch / ("covlm-bench-batch-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path copy = dir / "work.db";
  fs::copy_file(work, copy);
  if (spd.empty()) spd = covlm::db::WorkDb(copy).meta("spd_root").value_or("");

  double export_s = 0, import_s = 0, export_peak = 0, import_peak = 0;
  int64_t total_requests = 0;
  for (int round = 1; round <= max_rounds; ++round) {
    const fs::path out = dir / ("round" + std::to_string(round)), answers = dir / ("answers" + std::to_string(round));
    const covlm::bench::ChildResult e = covlm::bench::run_in_child([&] {
      covlm::drafts::BatchExportOptions o;
      o.drafts = round == 1 ? covlm::DraftOptions{} : covlm::drafts::recorded_batch_options(copy);
      o.drafts.drafter = "http";
      o.drafts.work_db = copy;
      o.drafts.spd_root = spd;
      if (round == 1) {
        o.drafts.client.model = "Qwen/Qwen3-VL-32B-Instruct";
        o.drafts.image_pixel_budget = budget;
      }
      o.drafts.log = nullptr;
      o.out_dir = out;
      o.shard_size = shard_size;
      const covlm::drafts::BatchExportReport r = covlm::drafts::export_batch(o);
      std::printf("round %d export: images: %zu encoded, %lld read from the encoded-image cache\n", round,
                  r.drafts.image_encodings, static_cast<long long>(r.images_from_store));
      return r.requests > 0 ? 0 : 10;
    });
    if (e.exit_code != 0 && e.exit_code != 10) {
      std::fprintf(stderr, "export failed (exit %d)\n", e.exit_code);
      return 1;
    }
    const json manifest = json::parse(std::ifstream(out / "manifest.json"));
    const int64_t requests = manifest["counts"]["requests"];
    int64_t bytes = 0;
    for (const auto& s : manifest["shards"]) bytes += s["bytes"].get<int64_t>();
    std::printf("round %d export: %lld requests (L2 %lld, L3 %lld, L4 %lld) in %zu files, %.1f MiB: %.2f s, peak %.0f MiB\n",
                round, static_cast<long long>(requests), static_cast<long long>(manifest["counts"]["L2"].get<int64_t>()),
                static_cast<long long>(manifest["counts"]["L3"].get<int64_t>()),
                static_cast<long long>(manifest["counts"]["L4"].get<int64_t>()), manifest["shards"].size(),
                static_cast<double>(bytes) / 1048576.0, e.seconds, e.peak_mib);
    {
      // What hosted batch APIs accept as a custom_id.
      const std::regex allowed("^[A-Za-z0-9_-]{1,64}$");
      int64_t ok = 0;
      size_t longest = 0;
      for (const auto& q : manifest["requests"]) {
        const std::string id = q["custom_id"];
        ok += std::regex_match(id, allowed);
        longest = std::max(longest, id.size());
      }
      std::printf("round %d custom_ids: %lld of %lld match ^[A-Za-z0-9_-]{1,64}$ (longest %zu); %.2f ms export per request\n",
                  round, static_cast<long long>(ok), static_cast<long long>(manifest["requests"].size()), longest,
                  requests > 0 ? 1000.0 * e.seconds / static_cast<double>(requests) : 0.0);
    }
    export_s += e.seconds;
    export_peak = std::max(export_peak, e.peak_mib);
    if (requests == 0) {
      std::printf("round %d: nothing left to ask\n", round);
      break;
    }
    total_requests += requests;
    fs::create_directories(answers);
    const auto t0 = std::chrono::steady_clock::now();
    for (const auto& s : manifest["shards"])
      answer_file(out / s["file"].get<std::string>(), answers / ("out-" + s["file"].get<std::string>()));
    std::printf("round %d engine (loopback answers, not covlm): %.2f s\n", round,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    fs::remove_all(out);
    const covlm::bench::ChildResult i = covlm::bench::run_in_child([&] {
      covlm::drafts::BatchImportOptions o;
      o.work_db = copy;
      o.spd_root = spd;
      o.inputs = {answers};
      o.log = nullptr;
      const auto r = covlm::drafts::import_batch(o);
      std::printf("round %d import: %lld answers, %lld versions written, %lld re-asks, next round %lld requests\n", round,
                  static_cast<long long>(r.imported), static_cast<long long>(r.drafts.drafted),
                  static_cast<long long>(r.drafts.reasks), static_cast<long long>(r.drafts.batch_pending));
      return r.unknown + r.malformed == 0 ? 0 : 4;
    });
    std::printf("round %d import: %.2f s, peak %.0f MiB (exit %d)\n", round, i.seconds, i.peak_mib, i.exit_code);
    import_s += i.seconds;
    import_peak = std::max(import_peak, i.peak_mib);
    fs::remove_all(answers);
  }
  std::printf("total: %lld requests; export %.1f s (peak %.0f MiB), import %.1f s (peak %.0f MiB), shard size %lld\n",
              static_cast<long long>(total_requests), export_s, export_peak, import_s, import_peak,
              static_cast<long long>(shard_size));
  fs::remove_all(dir);
  return 0;
}
