// Review throughput: offscreen sheets per second at 1600x900 for the 16 QA items of one frame
// and across frames (each frame's images decoded once), PNGs written; and the time to record
// one decision on a Full-durability work database (p50, p99). Targets: at least 20
// sheets/s on 2 cores, p99 at most 10 ms.
//
//   ./build/bench_sheets                      # generates a 1920x1080 sample and builds it
//   ./build/bench_sheets --work work.db --spd DATA/V2X-Seq-SPD
// The work database is copied; the original is not touched.
#include <unistd.h>

#include <cstdlib>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "builder/build.h"
#include "builder/synth/tree.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/sheet/offscreen.h"
#include "review/sheet/png_writer.h"
#include "review/sheet/sheet_source.h"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  return v[i];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Review sheets per second and decision latency"};
  fs::path work, spd, scratch;
  int frames = 60, sequences = 1, width = 1600, height = 900, png_threads = 2, decisions = 2000;
  app.add_option("--work", work, "a work database with drafts (default: generate and build one)");
  app.add_option("--spd", spd, "its V2X-Seq-SPD root (default: the database's meta spd_root)");
  app.add_option("--scratch", scratch, "where the generated sample and copies go (default: a temp dir)");
  app.add_option("--frames", frames, "generated vehicle frames per sequence")->capture_default_str();
  app.add_option("--sequences", sequences, "generated sequences")->capture_default_str();
  app.add_option("--width", width)->capture_default_str();
  app.add_option("--height", height)->capture_default_str();
  app.add_option("--png-threads", png_threads)->capture_default_str();
  app.add_option("--decisions", decisions, "decisions timed")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  // As `covlm review sheets` does (render_review_sheets): llvmpipe rasterises in the rendering
  // thread, leaving the other core to the PNG encoders.
  ::setenv("LP_NUM_THREADS", "0", 0);
  if (scratch.empty()) scratch = fs::temp_directory_path() / ("covlm-bench-sheets-" + std::to_string(getpid()));
  fs::create_directories(scratch);
  try {
    if (work.empty()) {
      covlm::synth::SynthOptions so;
      so.seed = 5;
      so.sequences = sequences;
      so.frames = frames;
      so.images = covlm::synth::ImageMode::KeyFrames;
      so.force = true;
      const auto t0 = Clock::now();
      covlm::synth::generate_tree(so, scratch / "sample");
      spd = scratch / "sample" / "V2X-Seq-SPD";
      work = scratch / "built.db";
      covlm::BuildOptions b;
      b.spd_root = spd;
      b.work_db = work;
      b.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
      b.drafts.drafter = "offline";
      b.log = nullptr;
      b.drafts.log = nullptr;
      covlm::run_build(b);
      std::printf("sample: %d x %d frames at 1920x1080, generated and built in %.1f s\n", sequences, frames,
                  seconds_since(t0));
    }
    const fs::path copy = scratch / "bench.db";
    fs::copy_file(work, copy, fs::copy_options::overwrite_existing);
    covlm::db::WorkDb db(copy, covlm::db::Durability::Normal);
    if (spd.empty()) spd = covlm::review::recorded_spd_root(db);

    // Key frames with their 16 QA items drafted, in item order.
    covlm::db::StatusFilter l3;
    l3.layer = "L3";
    std::vector<std::string> samples;
    std::vector<covlm::db::ItemStatus> items;
    for (auto& st : covlm::db::item_statuses(db.conn(), l3)) {
      if (st.version_no == 0) continue;
      if (samples.empty() || samples.back() != st.sample_id) samples.push_back(st.sample_id);
      items.push_back(std::move(st));
    }
    if (samples.empty()) throw std::runtime_error("the work database has no drafted QA items");
    // Decisions first, on their own copy, after a sync: each record_decision is its own durable
    // transaction (WAL, synchronous=FULL), and an fsync behind the sheets' 50 MB of freshly
    // written PNGs measures the page cache's flush, not the database.
    {
      const fs::path marks = scratch / "decisions.db";
      fs::copy_file(work, marks, fs::copy_options::overwrite_existing);
      covlm::db::WorkDb mdb(marks, covlm::db::Durability::Full);
      ::sync();
      std::vector<double> ms;
      ms.reserve(static_cast<size_t>(decisions));
      for (int i = 0; i < std::max(decisions, 1); ++i) {
        covlm::db::DecisionInput d;
        d.item_id = items[static_cast<size_t>(i) % items.size()].item_id;
        d.reviewer = "bench" + std::to_string(i % 4);
        d.new_reviewer = true;
        d.override_checks = "bench: the timing does not depend on the checks";
        d.source = "mark";
        if (i % 3 == 2) {
          d.verdict = covlm::db::Verdict::Reject;
          d.categories = {"2", "image_grounding"};
          d.note = "box misses the van";
        }
        const auto t0 = Clock::now();
        covlm::db::record_decision(mdb.conn(), d);
        ms.push_back(seconds_since(t0) * 1e3);
      }
      std::printf("decision_ms_p50: %.2f (record_decision, Full durability, %d decisions)\n", percentile(ms, 0.50),
                  decisions);
      std::printf("decision_ms_p99: %.2f (target <= 10; max %.2f)\n", percentile(ms, 0.99),
                  *std::max_element(ms.begin(), ms.end()));
    }
    std::printf("cores: %u; sheets at %dx%d, %d PNG threads; renderer: ", std::thread::hardware_concurrency(), width,
                height, png_threads);

    // One frame's 16 QA items, built from the database, rendered and written as PNGs. The first
    // pass warms the renderer (shaders, font atlas); later ones are timed, each from a cold frame
    // cache. Its own scope: one offscreen renderer at a time (each holds an ImGui context).
    {
      covlm::review::OffscreenOptions ro;
      ro.width = width;
      ro.height = height;
      covlm::review::OffscreenRenderer renderer(ro);
      std::printf("%s\n", renderer.gl_renderer().c_str());
      const fs::path out = scratch / "sheets";
      fs::create_directories(out);
      std::vector<covlm::db::ItemStatus> frame;
      for (const auto& st : items)
        if (st.sample_id == samples.front()) frame.push_back(st);
      double best = 0;
      uint64_t decoded = 0;
      for (int pass = 0; pass < 3; ++pass) {
        covlm::review::FrameSheetCache cache;
        renderer.clear_texture_cache();
        covlm::review::SheetPngWriter writer(png_threads);
        const auto t0 = Clock::now();
        for (const auto& st : frame) {
          auto sheet = covlm::review::sheet_for_item(cache, db, spd, st, "bench");
          writer.write(renderer.render(sheet), out / (st.item_id + ".png"));
        }
        writer.finish();
        const double s = seconds_since(t0);
        if (pass > 0) best = std::max(best, static_cast<double>(frame.size()) / s);
        decoded = cache.images_decoded();
      }
      std::printf("sheets_per_s_one_frame: %.1f (%zu QA sheets of %s, PNG written; %llu images decoded; target >= 20)\n",
                  best, frame.size(), samples.front().c_str(), static_cast<unsigned long long>(decoded));
    }

    // Every frame's QA items through the sheets command itself (database open and renderer start
    // included).
    {
      covlm::review::SheetsOptions so;
      so.work_db = copy;
      so.spd_root = spd;
      so.out = scratch / "sheets-across";
      so.filter.layer = "L3";
      so.width = width;
      so.height = height;
      so.png_threads = png_threads;
      const auto rep = covlm::review::render_review_sheets(so);
      std::printf("sheets_per_s_across_frames: %.1f (%lld sheets of %lld frames in %.2f s; %lld images decoded, %.2f "
                  "per frame; target >= 20)\n",
                  static_cast<double>(rep.sheets) / rep.seconds, static_cast<long long>(rep.sheets),
                  static_cast<long long>(rep.frames), rep.seconds, static_cast<long long>(rep.images_decoded),
                  rep.frames ? static_cast<double>(rep.images_decoded) / static_cast<double>(rep.frames) : 0.0);
    }
  } catch (const covlm::review::EglUnavailable& e) {
    std::fprintf(stderr, "no offscreen rendering: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  std::error_code ec;
  fs::remove_all(scratch, ec);
  return 0;
}
