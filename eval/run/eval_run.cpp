#include "eval/run/eval_run.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <stdexcept>
#include <thread>

#include "builder/util/parallel.h"
#include "builder/util/progress.h"
#include "builder/util/sha256.h"
#include "builder/vlm/image_cache.h"
#include "builder/vlm/jpeg_pass_through.h"
#include "builder/vlm/preflight.h"
#include "covlm/version.h"
#include "db/eval_run_db.h"
#include "eval/answer_normalize.h"
#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"
#include "eval/run/cdqa_prompt.h"
#include "eval/run/run_files.h"

namespace covlm::evalrun {
namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* task_name(Task t) { return t == Task::Cdqa ? "cdqa" : "cp"; }

Task parse_task(const std::string& name) {
  if (name == "cdqa") return Task::Cdqa;
  if (name == "cp") return Task::Cp;
  throw std::invalid_argument("unknown task '" + name + "' (expected cdqa or cp)");
}

namespace {

// One image of a request: a file at a pixel budget, or (CP blank) a black frame sized like the
// encoded file.
struct ImageSpec {
  ImageSpec(fs::path p, bool blank = false) : path(std::move(p)), blank_like(blank) {}
  fs::path path;
  bool blank_like = false;
  std::string key;       // what the request key and the hold counts name it by
  std::string file_key;  // the file's own key (for a blank, the image it is sized from)
};

struct Job {
  std::string sample_id, condition, split, token;
  std::string text;
  std::vector<ImageSpec> images;
  int64_t budget = 0;
  std::string key;
  json image_keys = json::array();
};

struct ReleaseInfo {
  std::string manifest_sha256;
  std::map<std::string, std::string> file_sha256;  // manifest.json's files: release-relative path -> SHA-256
  std::string dataset_prefix = "data/V2X-Seq-SPD/", release_prefix = "data/covlm_bench/";
  std::string release_toolkit;
};

ReleaseInfo read_release(const fs::path& release) {
  const fs::path m = release / "manifest.json";
  std::ifstream in(m, std::ios::binary);
  if (!in) throw std::runtime_error(m.string() + ": cannot read (is " + release.string() + " a covlm release?)");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const json j = json::parse(bytes, nullptr, false);
  if (!j.is_object() || j.value("format", "") != "covlm-release-v1")
    throw std::runtime_error(m.string() + ": field 'format': expected \"covlm-release-v1\"");
  ReleaseInfo r;
  r.manifest_sha256 = sha256_hex(bytes);
  const json opts = j.value("options", json::object());
  r.dataset_prefix = opts.value("dataset_prefix", r.dataset_prefix);
  r.release_prefix = opts.value("release_prefix", r.release_prefix);
  r.release_toolkit = j.value("provenance", json::object()).value("toolkit_version", "");
  for (const auto& f : j.value("files", json::array()))
    if (f.is_object() && f.contains("path") && f["path"].is_string())
      r.file_sha256[f["path"].get<std::string>()] = f.value("sha256", "");
  return r;
}

std::string strip_prefix(const std::string& p, const std::string& prefix) {
  return !prefix.empty() && p.rfind(prefix, 0) == 0 ? p.substr(prefix.size()) : p;
}

bool wants(const RunOptions& o, const std::string& condition) {
  return o.conditions.empty() || std::find(o.conditions.begin(), o.conditions.end(), condition) != o.conditions.end();
}

std::string where(const fs::path& file, int line) { return file.string() + ":" + std::to_string(line); }

std::string need_string(const json& row, const char* key, const fs::path& file, int line) {
  const auto it = row.find(key);
  if (it == row.end() || !it->is_string() || it->get<std::string>().empty())
    throw std::runtime_error(where(file, line) + ": field '" + key + "': expected a non-empty string");
  return it->get<std::string>();
}

fs::path existing(const fs::path& p, const fs::path& file, int line, const char* field) {
  if (!fs::is_regular_file(p))
    throw std::runtime_error(where(file, line) + ": field '" + field + "': " + p.string() + " does not exist");
  return p;
}

// The prompts file's rows, in order, with the frames the run takes (the first `limit`).
struct Selected {
  std::vector<eval::JsonlRow> rows;
  std::vector<std::string> frames;
  json decoding;
  fs::path file;
  std::string file_sha256;  // of the bytes read
};

Selected select_rows(const RunOptions& o) {
  Selected s;
  s.file = o.release / (o.task == Task::Cdqa ? "cdqa_eval/prompts.jsonl" : "cp_eval/prompts.jsonl");
  std::vector<eval::InputProblem> problems;
  const std::string text = eval::read_text_file(s.file);
  s.file_sha256 = sha256_hex(text);
  std::vector<eval::JsonlRow> all = eval::parse_jsonl(text, s.file.string(), problems);
  if (!problems.empty()) throw eval::InputError(problems);
  std::set<std::string> taken;
  for (auto& r : all) {
    const std::string id = need_string(r.value, "sample_id", s.file, r.line);
    if (!o.split.empty() && r.value.value("split", "") != o.split) continue;
    if (!taken.count(id)) {
      if (o.limit > 0 && static_cast<int64_t>(s.frames.size()) >= o.limit) continue;
      taken.insert(id);
      s.frames.push_back(id);
    }
    const json d = r.value.value("decoding", json());
    if (!d.is_object())
      throw std::runtime_error(where(s.file, r.line) + ": field 'decoding': expected the decoding settings (an object; a release exported "
                               "with rules-v1 has none: export it again with rules-v2 or later)");
    if (s.decoding.is_null()) s.decoding = d;
    else if (d != s.decoding)
      throw std::runtime_error(where(s.file, r.line) + ": field 'decoding': " + d.dump() + " differs from the first row's " +
                               s.decoding.dump() + " (one run has one decoding)");
    s.rows.push_back(std::move(r));
  }
  if (s.rows.empty())
    throw std::runtime_error(s.file.string() + ": no prompt" + (o.split.empty() ? "" : " of split '" + o.split + "'"));
  return s;
}

std::vector<Job> cdqa_jobs(const RunOptions& o, const Selected& s, const ReleaseInfo& rel) {
  std::vector<Job> jobs;
  for (const auto& r : s.rows) {
    Job j;
    j.sample_id = r.value["sample_id"];
    j.condition = need_string(r.value, "condition", s.file, r.line);
    if (!eval::normalize_condition(j.condition))
      throw std::runtime_error(where(s.file, r.line) + ": field 'condition': expected valid, ego_only, blank or shuffled");
    if (!wants(o, j.condition)) continue;
    j.split = r.value.value("split", "");
    j.budget = o.image_pixel_budget > 0 ? o.image_pixel_budget
                                        : r.value.value("image_pixel_budget", s.decoding.value("image_pixel_budget", int64_t{0}));
    if (j.budget <= 0) throw std::runtime_error(where(s.file, r.line) + ": field 'image_pixel_budget': expected a positive number");
    const json images = r.value.value("images", json());
    if (!images.is_array() || images.empty())
      throw std::runtime_error(where(s.file, r.line) + ": field 'images': expected the files the condition shows (a rules-v1 release has "
                               "no annotated views: export it again with rules-v2 or later)");
    for (const auto& p : images) {
      if (!p.is_string()) throw std::runtime_error(where(s.file, r.line) + ": field 'images': expected paths");
      j.images.push_back({existing(o.release / strip_prefix(p.get<std::string>(), rel.release_prefix), s.file, r.line, "images")});
    }
    j.text = cdqa_prompt_text(r.value, where(s.file, r.line));
    jobs.push_back(std::move(j));
  }
  return jobs;
}

// The paper's CP controls: the ego image always; the matched roadside image, none, a black frame
// of its size, or another scene's roadside image. The prompt text stays the same.
std::vector<Job> cp_jobs(const RunOptions& o, const Selected& s, const ReleaseInfo& rel) {
  if (o.spd_root.empty())
    throw std::runtime_error("eval run --task cp: the CP prompts name camera images of the source tree: pass --spd DIR");
  std::vector<Job> jobs;
  auto image = [&](const json& row, const char* field, int line) {
    return existing(o.spd_root / strip_prefix(need_string(row, field, s.file, line), rel.dataset_prefix), s.file, line, field);
  };
  for (const auto& r : s.rows) {
    const json& v = r.value;
    const std::string prompt = need_string(v, "prompt", s.file, r.line);
    const int64_t budget = o.image_pixel_budget > 0 ? o.image_pixel_budget
                                                    : v.value("image_pixel_budget", s.decoding.value("image_pixel_budget", int64_t{0}));
    if (budget <= 0) throw std::runtime_error(where(s.file, r.line) + ": field 'image_pixel_budget': expected a positive number");
    const fs::path ego = image(v, "ego_image", r.line);
    const bool has_infra = v.contains("infra_image") && v["infra_image"].is_string();
    for (std::string_view c : eval::kConditions) {
      const std::string cond(c);
      if (!wants(o, cond)) continue;
      Job j;
      j.sample_id = v["sample_id"];
      j.condition = cond;
      j.split = v.value("split", "");
      j.token = v.value("token", "");
      j.text = prompt;
      j.budget = budget;
      j.images.push_back({ego});
      if (cond == "valid" && has_infra) j.images.push_back({image(v, "infra_image", r.line)});
      if (cond == "blank" && has_infra) j.images.push_back({image(v, "infra_image", r.line), true});
      if (cond == "shuffled") {
        if (!v.contains("shuffled_infra_image") || !v["shuffled_infra_image"].is_string()) continue;  // no donor: missing
        j.images.push_back({image(v, "shuffled_infra_image", r.line)});
      }
      jobs.push_back(std::move(j));
    }
  }
  return jobs;
}

// Every release file a run reads must be the one manifest.json lists, or the run's provenance
// (the manifest's hash) would name files it did not use. `read`: release-relative path ->
// SHA-256 of the bytes read. Returns the files that differ ({path, manifest_sha256, sha256}),
// empty unless `allow` (otherwise a difference throws, naming the files).
json check_release_files(const RunOptions& o, const ReleaseInfo& rel, const std::map<std::string, std::string>& read) {
  json modified = json::array();
  std::string listed;
  for (const auto& [path, sha] : read) {
    const auto it = rel.file_sha256.find(path);
    if (it != rel.file_sha256.end() && it->second == sha) continue;
    modified.push_back({{"path", path}, {"manifest_sha256", it == rel.file_sha256.end() ? json() : json(it->second)},
                        {"sha256", sha}});
    if (modified.size() <= 5)
      listed += "\n  " + (o.release / path).string() + ": SHA-256 " + sha.substr(0, 16) + "..., " +
                (it == rel.file_sha256.end() ? std::string("not listed in manifest.json")
                                             : "manifest.json lists " + it->second.substr(0, 16) + "...");
  }
  if (!modified.empty() && !o.allow_modified_release)
    throw std::runtime_error((o.release / "manifest.json").string() + ": " + std::to_string(modified.size()) +
                             " release file(s) the run reads differ from the manifest:" + listed +
                             (modified.size() > 5 ? "\n  ..." : "") +
                             "\n(export the release again, or pass --allow-modified-release to run on these files and "
                             "record their actual hashes in run.json)");
  return modified;
}

// A run folder belongs to one task, model, release and decoding: a resume under other settings
// would mix answers to different questions.
void check_or_set_meta(db::Connection& c, const std::map<std::string, std::string>& want, const fs::path& out) {
  const auto have = db::eval_run_meta(c);
  for (const auto& [k, v] : want) {
    const auto it = have.find(k);
    if (it != have.end() && it->second != v)
      throw std::runtime_error(out.string() + ": this run was started with " + k + " " + it->second + ", not " + v +
                               "; use another --out for a new run");
  }
  db::Transaction tx(c);
  for (const auto& [k, v] : want) db::set_eval_run_meta(c, k, v);
  tx.commit();
}

// How a request is named in logs and errors: its frame and condition.
std::string caller_id(const Job& j) { return j.sample_id + "/" + j.condition; }

class Runner {
 public:
  Runner(const RunOptions& o, std::vector<Job>& jobs, db::Connection& db, RunReport& rep)
      : o_(o), jobs_(jobs), db_(db), rep_(rep), progress_(o.log, "eval run", 0, o.progress_interval_s) {}

  void run(const vlm::ClientConfig& config, bool preflight) {
    std::vector<size_t> todo;
    std::map<std::string, int> uses;
    std::set<std::string> files;
    for (size_t i = 0; i < jobs_.size(); ++i) {
      const Job& j = jobs_[i];
      if (auto hit = db::lookup_response(db_, j.key); hit && (hit->status == "ok" || hit->status == "truncated")) {
        ++rep_.stored;
        continue;
      }
      todo.push_back(i);
      for (const auto& im : j.images) {
        ++uses[im.key];
        if (im.blank_like) ++uses[im.file_key];  // the blank is sized from the file's encoding
        else files.insert(im.file_key);
      }
    }
    rep_.source_images = files.size();
    progress_.set_total(static_cast<int64_t>(todo.size()));
    if (todo.empty()) {
      finish();
      return;
    }
    for (size_t i : todo) index_of_.emplace(caller_id(jobs_[i]), i);
    if (preflight) vlm::preflight(config);
    vlm::ClientConfig c = config;
    if (o_.log && !c.log) c.log = [this](const std::string& line) { progress_.note(line); };
    client_ = std::make_unique<vlm::VlmClient>(std::move(c));
    uses_ = std::move(uses);
    todo_ = std::move(todo);
    const size_t target = static_cast<size_t>(std::max(2 * client_->config().max_in_flight, 4));
    const int n_workers = resolve_threads(o_.encode_threads);
    const auto asking_from = Clock::now();
    std::vector<std::thread> workers;
    for (int w = 0; w < n_workers; ++w) workers.emplace_back([this, target] { work(target); });
    auto last_release = Clock::now();
    while (true) {
      std::vector<vlm::Result> results = client_->poll(50);
      if (!results.empty()) store(results);
      take_errors();
      progress_.asked(progress_asked_.exchange(0));
      if (!client_->gave_up().empty()) stop_ = true;
      if (workers_done_ == n_workers && client_->pending() == 0) break;
      if (Clock::now() - last_release > std::chrono::seconds(1)) {
        cache_.release_unused();
        last_release = Clock::now();
      }
      progress_.tick();
    }
    for (auto& t : workers) t.join();
    rep_.asking_seconds = std::chrono::duration<double>(Clock::now() - asking_from).count();
    take_errors();
    const auto unasked = static_cast<int64_t>(todo_.size() - std::min(todo_.size(), next_.load()));
    rep_.not_started += unasked;
    progress_.not_started(unasked);
    rep_.gave_up = client_->gave_up();
    rep_.prefix = client_->prefix_counts();
    if (!rep_.gave_up.empty())
      progress_.note("eval run: stopped: " + rep_.gave_up + "; what arrived is stored, a rerun asks for the rest");
    rep_.image_encodings = cache_.encode_count();
    rep_.images_sent_as_is = sent_as_is_;
    finish();
  }

  void finish() {
    rep_.summary = progress_.summary();
    progress_.finish();
  }

 private:
  // A held image is reused as is; a file is sent as its own bytes when it already fits
  // (jpeg_pass_through.h: the release's views), else encoded once through the cache.
  vlm::ImageCache::Image get(const ImageSpec& im, int64_t budget) {
    {
      // One worker prepares a key; another that needs it meanwhile waits for it.
      std::unique_lock<std::mutex> l(m_);
      cv_.wait(l, [&] { return !preparing_.count(im.key); });
      if (const auto it = held_.find(im.key); it != held_.end()) return it->second;
      preparing_.insert(im.key);
    }
    struct Done {
      Runner& r;
      const std::string& key;
      ~Done() {
        {
          std::lock_guard<std::mutex> l(r.m_);
          r.preparing_.erase(key);
        }
        r.cv_.notify_all();
      }
    } done{*this, im.key};
    vlm::ImageCache::Image img;
    if (im.blank_like) {
      ImageSpec file(im.path);
      file.key = file.file_key = im.file_key;
      const vlm::ImageCache::Image base = get(file, budget);
      img = cache_.get_blank(base->width, base->height);
      std::lock_guard<std::mutex> l(m_);
      blanks_.emplace(std::make_pair(img->width, img->height), img);  // a few kB each: kept for the run
    } else {
      const std::string bytes = read_file_bytes(im.path);
      if (auto same = vlm::pass_through_jpeg(bytes, budget)) {
        img = std::make_shared<const vlm::EncodedImage>(std::move(*same));
        ++sent_as_is_;
      } else {
        img = cache_.get_bytes(bytes, budget);
      }
    }
    hold(im.key, img);
    return img;
  }

  // Images stay held while a later request will show them, so each is encoded once per run.
  void hold(const std::string& key, const vlm::ImageCache::Image& img) {
    std::lock_guard<std::mutex> l(m_);
    held_.emplace(key, img);
  }
  void used(const std::string& key) {
    std::lock_guard<std::mutex> l(m_);
    if (--uses_[key] <= 0) held_.erase(key);
  }

  void work(size_t target) {
    for (size_t i = next_++; i < todo_.size() && !stop_; i = next_++) {
      while (!stop_ && client_->pending() >= target) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      if (stop_) {
        --next_;  // not taken
        break;
      }
      const size_t ji = todo_[i];
      const Job& j = jobs_[ji];
      try {
        vlm::Request r;
        r.caller_id = caller_id(j);
        // A frame's controls (CP) or conditions (CDQA) start with the same first image.
        r.affinity_key = j.images.empty() ? "" : j.images.front().key;
        for (const auto& im : j.images) r.parts.push_back(vlm::image_part(vlm::data_url_of(get(im, j.budget))));
        r.parts.push_back(vlm::text_part(j.text));
        client_->submit(std::move(r), vlm::VlmClient::BuildBody::Now);  // the queue is bounded by target
        progress_asked_++;
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> l(m_);
        errors_.push_back(caller_id(j) + ": " + e.what());
      }
      for (const auto& im : j.images) {
        used(im.key);
        if (im.blank_like) used(im.file_key);
      }
    }
    ++workers_done_;
  }

  void take_errors() {
    std::vector<std::string> e;
    {
      std::lock_guard<std::mutex> l(m_);
      e.swap(errors_);
    }
    for (const auto& s : e) {
      progress_.note("eval run: " + s + " (not asked; a rerun tries again)");
      ++rep_.failed;
      progress_.failed("image");
    }
  }

  // One transaction per poll turn: a kill loses only what was still in flight.
  void store(std::vector<vlm::Result>& results) {
    db::Transaction tx(db_);
    for (vlm::Result& r : results) {
      const Job& j = jobs_.at(index_of_.at(r.caller_id));
      progress_.request_ended(r.attempts, r.status != vlm::ResultStatus::GaveUp && r.http_code > 0);
      if (r.status == vlm::ResultStatus::GaveUp) {
        ++rep_.not_started;
        progress_.not_started();
        continue;
      }
      ++rep_.sent;
      const bool ok = r.status == vlm::ResultStatus::Ok || r.status == vlm::ResultStatus::Truncated;
      if (!ok) {
        ++rep_.failed;
        progress_.note("eval run: " + r.caller_id + ": " + vlm::to_string(r.status) + ": " + r.error);
      }
      db::CachedResponse c;
      c.request_key = j.key;
      c.model = r.sampling.model;
      c.server_model = r.server_model;
      c.params_json = params_.dump();
      c.prompt_sha256 = r.body_sha256;
      c.image_hashes_json = j.image_keys.dump();
      c.status = vlm::to_string(r.status);
      c.http_code = r.http_code;
      c.content = r.content;
      c.raw_response = r.raw_body;
      c.attempts = r.attempts;
      c.elapsed_s = r.elapsed_s;
      c.prompt_tokens = r.prompt_tokens;
      c.completion_tokens = r.completion_tokens;
      db::store_response(db_, c);
      db::record_eval_answer(db_, j.sample_id, j.condition, j.key);
      if (ok) progress_.passed();
      else progress_.failed(r.http_code > 0 ? "HTTP " + std::to_string(r.http_code) : vlm::to_string(r.status));
    }
    tx.commit();
  }

  const RunOptions& o_;
  std::vector<Job>& jobs_;
  db::Connection& db_;
  RunReport& rep_;
  Progress progress_;
  std::unique_ptr<vlm::VlmClient> client_;
  vlm::ImageCache cache_;
  std::vector<size_t> todo_;
  std::atomic<size_t> next_{0};
  std::atomic<int> workers_done_{0};
  std::atomic<bool> stop_{false};
  std::atomic<size_t> sent_as_is_{0};
  std::mutex m_;
  std::map<std::string, int> uses_;
  std::map<std::string, vlm::ImageCache::Image> held_;
  std::set<std::string> preparing_;
  std::map<std::pair<int, int>, vlm::ImageCache::Image> blanks_;
  std::condition_variable cv_;
  std::vector<std::string> errors_;
  std::map<std::string, size_t> index_of_;  // caller id -> job (read-only once workers run)
  std::atomic<int64_t> progress_asked_{0};  // submitted by the workers, not yet counted

 public:
  json params_;
};

}  // namespace

RunReport run_model_eval(const RunOptions& o) {
  const auto t0 = Clock::now();
  if (o.client.model.empty()) throw std::runtime_error("eval run: --model is required (the served model name)");
  for (const auto& c : o.conditions)
    if (!eval::normalize_condition(c) || *eval::normalize_condition(c) != c)
      throw std::runtime_error("eval run: unknown condition '" + c + "' (expected valid, ego_only, blank, shuffled)");
  const ReleaseInfo rel = read_release(o.release);
  const Selected sel = select_rows(o);
  std::vector<Job> jobs = o.task == Task::Cdqa ? cdqa_jobs(o, sel, rel) : cp_jobs(o, sel, rel);
  if (jobs.empty()) throw std::runtime_error(sel.file.string() + ": no prompt of the conditions asked for");

  // The release's decoding: temperature, max new tokens, repetition penalty (a vLLM extra).
  vlm::ClientConfig config = o.client;
  config.temperature = sel.decoding.value("temperature", 0.0);
  config.max_tokens = sel.decoding.value("max_new_tokens", config.max_tokens);
  json extra = config.extra_body.empty() ? json::object() : json::parse(config.extra_body, nullptr, false);
  if (!extra.is_object()) throw std::runtime_error("eval run: --extra-body: expected a JSON object");
  if (sel.decoding.contains("repetition_penalty") && !extra.contains("repetition_penalty"))
    extra["repetition_penalty"] = sel.decoding["repetition_penalty"];
  config.extra_body = extra.empty() ? "" : extra.dump();
  vlm::VlmClient check(config);  // a bad configuration stops the run before anything is read or sent

  json params = {{"temperature", config.temperature}, {"seed", config.seed}, {"max_tokens", config.max_tokens},
                 {"extra_body", extra},
                 {"prompt_version", o.task == Task::Cdqa ? kCdqaRunPromptVersion : sel.rows[0].value.value("prompt_version", "")}};
  // Every file's hash, on every core: a request's key names its images by content.
  std::map<fs::path, std::string> file_sha;
  for (const Job& j : jobs)
    for (const auto& im : j.images) file_sha.emplace(im.path, "");
  {
    std::vector<std::pair<const fs::path, std::string>*> slots;
    for (auto& entry : file_sha) slots.push_back(&entry);
    parallel_for(slots.size(), o.encode_threads, [&](size_t i) { slots[i]->second = sha256_file_hex(slots[i]->first); });
  }
  for (Job& j : jobs) {
    std::vector<std::string> keys;
    for (auto& im : j.images) {
      const std::string& sha = file_sha.at(im.path);
      im.file_key = sha + "@" + std::to_string(j.budget) + vlm::encoder_key_suffix();
      im.key = (im.blank_like ? "blank-like:" : "") + im.file_key;
      keys.push_back(im.key);
    }
    j.image_keys = keys;
    json p = params;
    p["image_pixel_budget"] = j.budget;
    j.key = db::request_key(config.model, p, j.text, keys);
  }

  std::map<std::string, std::string> read_sha;
  auto in_release = [&](const fs::path& p) -> std::optional<std::string> {
    const fs::path r = p.lexically_relative(o.release);
    if (r.empty() || *r.begin() == "..") return std::nullopt;
    return r.generic_string();
  };
  read_sha[*in_release(sel.file)] = sel.file_sha256;
  const fs::path refs = o.task == Task::Cdqa ? o.release / eval::kCdqaReferencesPath : eval::cp_references_in(o.release);
  if (const auto r = in_release(refs)) read_sha[*r] = sha256_file_hex(refs);
  for (const auto& [path, sha] : file_sha)
    if (const auto r = in_release(path)) read_sha[*r] = sha;
  const json modified = check_release_files(o, rel, read_sha);

  // A new run checks the servers before it creates anything; a resume only when it has
  // something to ask (a finished run rescored needs no server).
  bool preflighted = false;
  if (o.preflight && !fs::exists(o.out / "run.db")) {
    vlm::preflight(config);
    preflighted = true;
  }
  fs::create_directories(o.out);
  auto db = db::open_eval_run_db(o.out / "run.db");
  check_or_set_meta(*db,
                    {{"format", kRunFormat},
                     {"task", task_name(o.task)},
                     {"model", config.model},
                     {"release_manifest_sha256", rel.manifest_sha256},
                     {"decoding", sel.decoding.dump()},
                     {"image_budget", o.image_pixel_budget > 0 ? std::to_string(o.image_pixel_budget) : "the prompts'"},
                     {"prompt_version", params["prompt_version"].get<std::string>()}},
                    o.out);

  RunReport rep;
  rep.requests = static_cast<int64_t>(jobs.size());
  Runner runner(o, jobs, *db, rep);
  runner.params_ = params;
  runner.run(config, o.preflight && !preflighted);

  RunRecord record;
  record.task = o.task;
  record.release = o.release;
  record.out = o.out;
  record.split = o.split;
  record.frames = sel.frames;
  record.limited = o.limit > 0;
  record.decoding = sel.decoding;
  record.params = params;
  record.prompts_file = sel.file;
  record.manifest_sha256 = rel.manifest_sha256;
  record.release_toolkit = rel.release_toolkit;
  record.model = config.model;
  record.image_budget = o.image_pixel_budget;
  record.modified_files = modified;
  for (const auto& j : jobs) record.asked.push_back({j.sample_id, j.condition, j.key, j.split, j.token});
  finish_run(record, *db, rep);
  rep.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  write_run_json(record, rep);
  return rep;
}

}  // namespace covlm::evalrun
