#include "builder/drafts/drafting.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <stdexcept>
#include <thread>

#include "builder/frame/frame_context.h"
#include "builder/drafts/batch_hooks.h"
#include "builder/drafts/evaluate.h"
#include "builder/drafts/offline.h"
#include "builder/drafts/prompts.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/util/progress.h"
#include "builder/util/sha256.h"
#include "builder/vlm/image_cache.h"
#include "builder/vlm/preflight.h"
#include "covlm/version.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/request_cache.h"
#include "db/work_db.h"

namespace covlm {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

struct Inputs {
  Rules rules;
  TemplateSet templates;
  drafts::PromptSet prompts;
};

Inputs load_inputs(const DraftOptions& o) {
  return {load_rules(o.rules_file.empty() ? default_rules_path() : o.rules_file),
          load_templates(o.templates_dir.empty() ? templates_dir() : o.templates_dir),
          drafts::load_prompts(o.prompts_file.empty() ? drafts::default_prompts_path() : o.prompts_file)};
}

bool wants(const DraftOptions& o, const std::string& layer) {
  const auto l = parse_layer(layer);
  return l && std::find(o.layers.begin(), o.layers.end(), *l) != o.layers.end();
}

// The items of a frame: L2, the L3 records (those with an answer to draft), and L4 for a CP
// example.
std::vector<db::Item> items_of(const FrameRecord& f, const std::vector<CdqaItem>& cdqa, bool cp_example) {
  std::vector<db::Item> out;
  const std::string& s = f.sample_id;
  out.push_back({db::item_id_for(s, "L2"), "L2", s, "", 0});
  for (size_t i = 0; i < cdqa.size(); ++i)
    // A rule answer that does not exist leaves nothing to hold a draft to: not an item.
    if (!is_not_drafted(cdqa[i]))
      out.push_back({db::item_id_for(s, "L3", cdqa[i].template_id), "L3", s, cdqa[i].template_id, static_cast<int>(i)});
  if (cp_example) out.push_back({db::item_id_for(s, "L4"), "L4", s, "", 0});
  return out;
}

struct FrameImages {
  vlm::ImageCache::Image ego, road;
  std::string error;
};

// Encodes the images of upcoming frames on worker threads, a bounded distance ahead of the
// dispatcher, so the event loop never waits for JPEG work it could have overlapped.
class ImagePrefetcher {
 public:
  ImagePrefetcher(vlm::ImageCache& cache, std::vector<std::pair<std::filesystem::path, std::filesystem::path>> paths,
                  int64_t budget, size_t ahead, int threads)
      : cache_(cache), paths_(std::move(paths)), budget_(budget), ahead_(ahead), done_(paths_.size()) {
    for (int t = 0; t < std::max(1, threads); ++t) workers_.emplace_back([this] { work(); });
  }
  ~ImagePrefetcher() {
    {
      std::lock_guard<std::mutex> l(m_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& w : workers_) w.join();
  }
  // Whether take(i) would return at once; asking also lets the encoders run ahead of i.
  bool ready(size_t i) {
    std::lock_guard<std::mutex> l(m_);
    if (wanted_ < i) {
      wanted_ = i;
      cv_.notify_all();
    }
    return done_[i].has_value();
  }
  FrameImages take(size_t i) {
    std::unique_lock<std::mutex> l(m_);
    wanted_ = std::max(wanted_, i);
    cv_.notify_all();
    cv_.wait(l, [&] { return done_[i].has_value(); });
    FrameImages out = std::move(*done_[i]);
    done_[i].reset();
    return out;
  }

 private:
  void work() {
    while (true) {
      size_t i = 0;
      {
        std::unique_lock<std::mutex> l(m_);
        cv_.wait(l, [&] { return stop_ || (next_ < paths_.size() && next_ <= wanted_ + ahead_); });
        if (stop_) return;
        i = next_++;
      }
      FrameImages fi;
      try {
        fi.ego = cache_.get_file(paths_[i].first, budget_);
        fi.road = paths_[i].second.empty() ? cache_.get_blank(fi.ego->width, fi.ego->height)
                                           : cache_.get_file(paths_[i].second, budget_);
      } catch (const std::exception& e) {
        fi.error = e.what();
      }
      std::lock_guard<std::mutex> l(m_);
      done_[i] = std::move(fi);
      cv_.notify_all();
    }
  }
  vlm::ImageCache& cache_;
  std::vector<std::pair<std::filesystem::path, std::filesystem::path>> paths_;
  int64_t budget_;
  size_t ahead_;
  std::vector<std::optional<FrameImages>> done_;
  size_t wanted_ = 0, next_ = 0;
  bool stop_ = false;
  std::mutex m_;
  std::condition_variable cv_;
  std::vector<std::thread> workers_;
};

struct FrameWork {
  std::unique_ptr<FrameContext> ctx;
  std::optional<json> l2;         // the current L2 annotation, once there is one
  std::vector<db::Item> waiting;  // L3/L4 items waiting for the L2 description
  FrameImages images;
  int outstanding = 0;
};

struct Job {
  db::Item item;
  FrameWork* fw = nullptr;
  const CdqaItem* cdqa = nullptr;
  const CdqaTemplate* tpl = nullptr;
  int attempt = 1;
  std::vector<std::string> failures;  // of the previous attempt, stated in this one's prompt
  int version_no = 1;                 // a regenerated draft follows the rejected version
  std::string review_note;            // why a reviewer asked for a new draft (every attempt states it)
  std::string prompt, key;
  json params, image_hashes;
  int max_tokens = 0;       // 0: the client's; set once for the re-ask of an answer cut at max_tokens
  bool length_reask = false;  // that re-ask was made
};

class Drafter {
 public:
  Drafter(const DraftOptions& o, const Inputs& in, db::WorkDb& db, DraftReport& report)
      : o_(o), in_(in), db_(db), report_(report), http_(o.drafter == "http"), batch_(o.batch),
        online_(http_ && !batch_), progress_(o.log, "drafts", 0, o.progress_interval_s) {
    if (o.drafter != "http" && o.drafter != "offline")
      throw std::runtime_error("unknown drafter '" + o.drafter + "' (expected http or offline)");
    if (batch_ && !http_) throw std::runtime_error("batch drafting shapes its requests as the http drafter does (drafter http)");
    if (batch_ && o.refresh) throw std::runtime_error("batch drafting cannot --refresh: import the answers instead");
    if (o.max_attempts < 1) throw std::runtime_error("max attempts must be at least 1");
    // A bad client configuration (an extra body that sets "model", say) stops the run before
    // anything else; the client itself starts when there is something to draft.
    if (http_) vlm::VlmClient check(o.client);
  }

  void run() {
    // Register every frame's items, then work out which frames have something to draft.
    const std::vector<FrameRecord> frames = db_.frames();
    std::vector<std::pair<size_t, std::vector<db::Item>>> todo;  // frame index, its undrafted items
    {
      db::Transaction tx(db_.conn());
      for (const FrameRecord& f : frames) {
        const auto plan = db_.plan(f.sample_id);
        db::upsert_items(db_.conn(), items_of(f, db_.cdqa_items(f.sample_id), is_cp_example(f, plan)));
      }
      tx.commit();
    }
    std::map<std::string, std::vector<db::Item>> undrafted;
    if (o_.regenerate) {
      // The items a reviewer rejected and asked to regenerate: a new version each.
      std::map<std::string, db::Item> by_id;
      for (auto& it : db::items(db_.conn())) by_id[it.item_id] = it;
      for (const auto& r : db::open_regeneration_requests(db_.conn())) {
        if (!by_id.count(r.item_id) || !wants(o_, by_id[r.item_id].layer)) continue;
        const auto cur = db::current_version(db_.conn(), r.item_id);
        std::string cats;
        for (const auto& d : db::decisions(db_.conn(), r.item_id))
          if (d.version_no == r.version_no && d.verdict == "reject")
            for (const auto& k : d.categories) cats += (cats.empty() ? "" : ", ") + k;
        regen_[r.item_id] = {cur ? cur->version_no + 1 : 1,
                             "review: a reviewer rejected the previous version" + (cats.empty() ? "" : " (" + cats + ")") +
                                 (r.note.empty() ? "" : ": " + r.note)};
        undrafted[by_id[r.item_id].sample_id].push_back(by_id[r.item_id]);
        ++report_.items;
      }
    }
    for (const Layer l : kDraftedLayers) {
      const std::string layer(layer_name(l));
      if (o_.regenerate || !wants(o_, layer)) continue;
      const auto ids = db::undrafted_item_ids(db_.conn(), layer);
      const auto all = db::items(db_.conn(), layer);
      report_.items += static_cast<int64_t>(all.size());
      report_.already_drafted += static_cast<int64_t>(all.size() - ids.size());
      std::set<std::string> want(ids.begin(), ids.end());
      for (const auto& it : all)
        if (want.count(it.item_id)) undrafted[it.sample_id].push_back(it);
    }
    int64_t total = 0;
    for (size_t i = 0; i < frames.size(); ++i)
      if (auto it = undrafted.find(frames[i].sample_id);
          it != undrafted.end() && (!batch_ || batch_->wants_frame(frames[i].sample_id))) {
        todo.emplace_back(i, std::move(it->second));
        total += static_cast<int64_t>(todo.back().second.size());
      }
    if (o_.limit > 0) total = std::min(total, o_.limit);
    progress_.set_total(total);
    if (todo.empty()) {
      finish();
      return;
    }
    if (online_) start_client();
    if (batch_) {
      for (const auto& im : batch_->known_images()) cache_.add_known(im);
      cache_.set_store(batch_->image_store());
    }

    std::unique_ptr<ImagePrefetcher> prefetch;
    if (http_) {
      std::vector<std::pair<std::filesystem::path, std::filesystem::path>> paths;
      for (const auto& [fi, items] : todo) {
        const FrameRecord& f = frames[fi];
        paths.emplace_back(o_.spd_root / f.ego_image,
                           f.roadside_present && !f.infra_image.empty() ? o_.spd_root / f.infra_image : "");
      }
      const int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
      prefetch = std::make_unique<ImagePrefetcher>(cache_, std::move(paths), o_.image_pixel_budget, 16, threads);
    }

    const size_t queue_target = online_ ? static_cast<size_t>(std::max(2 * o_.client.max_in_flight, 4)) : 1;
    size_t next = 0;
    while (true) {
      // A frame whose images are still being encoded waits, unless there is nothing else to do:
      // blocking here would stop the event loop with requests in flight.
      while (next < todo.size() && !gave_up() && in_flight() < queue_target && !limit_reached() &&
             (!prefetch || in_flight() == 0 || prefetch->ready(next))) {
        activate(frames[todo[next].first], std::move(todo[next].second), prefetch ? prefetch->take(next) : FrameImages{});
        ++next;
        // Batch mode never waits for a server: frames are done as soon as they are activated,
        // and keeping them would hold every frame's images.
        if (batch_ && frames_.size() > 64) retire_frames();
      }
      if (in_flight() == 0) {
        if (next >= todo.size() || limit_reached() || gave_up()) break;
        continue;
      }
      for (vlm::Result& r : client_->poll(100)) on_result(std::move(r));
      if (frames_.size() > 64) retire_frames();
      progress_.set_status(server_status());
      progress_.tick();  // a line every interval, also while waiting for a server
    }
    if (client_) report_.prefix = client_->prefix_counts();
    if (gave_up()) {
      report_.gave_up = client_->gave_up();
      int64_t left = 0;
      for (size_t i = next; i < todo.size(); ++i) left += static_cast<int64_t>(todo[i].second.size());
      report_.not_started += left;
      progress_.not_started(left);
      progress_.note("drafts: stopped: " + report_.gave_up + "; what arrived is stored, a rerun asks for the rest");
    }
    finish();
  }

 private:
  void finish() {
    report_.summary = progress_.summary();
    progress_.finish();
  }

  bool limit_reached() const { return o_.limit > 0 && started_ >= o_.limit; }
  size_t in_flight() const { return client_ ? client_->pending() : 0; }
  // The HTTP drafter's configuration: the client's online, the options' in batch mode.
  const vlm::ClientConfig& cfg() const { return client_ ? client_->config() : o_.client; }
  bool gave_up() const { return client_ && !client_->gave_up().empty(); }

  // Before anything is sent: every server answers and serves the model (the give-up bound
  // counts from the client's start, after this).
  void start_client() {
    if (o_.preflight) vlm::preflight(o_.client);
    vlm::ClientConfig c = o_.client;
    // Failed attempts are worth a line each (the client redacts the key from them).
    if (o_.log && !c.log) c.log = [this](const std::string& line) { progress_.note(line); };
    client_ = std::make_unique<vlm::VlmClient>(std::move(c));
  }

  std::string server_status() const {
    const auto failing = client_->failing_for_s();
    if (!failing) return "";
    char b[160];
    const double bound = client_->config().give_up_after_s;
    if (bound > 0) std::snprintf(b, sizeof b, "every server failing for %.0f s (giving up at %.0f s)", *failing, bound);
    else std::snprintf(b, sizeof b, "every server failing for %.0f s", *failing);
    return b;
  }

  void activate(const FrameRecord& f, std::vector<db::Item> items, FrameImages images) {
    auto fw = std::make_unique<FrameWork>();
    fw->ctx = load_frame_context(db_, f);
    fw->images = std::move(images);
    // L3 and L4 prompts quote the L2 description: only one that passed its checks (or that a
    // reviewer corrected) is worth building on.
    bool l2_failed = false;
    if (auto v = db::current_version(db_.conn(), db::item_id_for(f.sample_id, "L2"))) {
      if (v->draft_status == "passed" || v->origin == "corrected") fw->l2 = json::parse(v->content_json);
      else l2_failed = true;
    }
    FrameWork* w = fw.get();
    frames_.push_back(std::move(fw));
    if (!w->images.error.empty()) {
      progress_.note("drafts: " + f.sample_id + ": " + w->images.error);
      // Nothing is recorded: the items stay undrafted and a rerun (with the image fixed) takes them up.
      report_.no_draft += static_cast<int64_t>(items.size());
      progress_.failed("image", static_cast<int64_t>(items.size()));
      return;
    }
    for (const auto& it : items) {
      if (limit_reached()) break;
      if (it.layer != "L2" && !w->l2) {
        // Its L2 description comes first (this run drafts it, or a later one must). Waiting is
        // not asking: it does not count against --limit.
        if (l2_failed) block(kL2Failed, 1);
        else if (wants(o_, "L2")) w->waiting.push_back(it);
        else block(kL2NotDrafted, 1);
        continue;
      }
      ++started_;
      start_item(w, it);
    }
    // In batch mode every answer is handled before this point: items still waiting have an L2
    // that is the next round's (or got an error line), as a failed L2 leaves them online.
    if (batch_) release_waiting(w, kL2NextRound);
  }

  // Why an L3/L4 item is not asked in this run.
  static constexpr const char* kL2Failed = "L2 failed its checks";
  static constexpr const char* kL2NotAnswered = "L2 not answered";
  static constexpr const char* kL2NotDrafted = "L2 not drafted";
  static constexpr const char* kL2NextRound = "L2 in the next batch round";

  void block(const char* reason, int64_t n) {
    if (n <= 0) return;
    (reason == kL2Failed ? report_.waiting_for_failed_l2 : report_.blocked) += n;
    progress_.waiting(reason, n);
  }

  // The frame's L2 will not be usable in this run: its waiting items wait for a later one.
  void release_waiting(FrameWork* w, const char* reason) {
    block(reason, static_cast<int64_t>(w->waiting.size()));
    w->waiting.clear();
  }

  void start_item(FrameWork* w, const db::Item& it) {
    auto job = std::make_unique<Job>();
    job->item = it;
    job->fw = w;
    if (it.layer == "L3") {
      for (const auto& c : w->ctx->cdqa)
        if (c.template_id == it.template_id) job->cdqa = &c;
      job->tpl = in_.templates.find(it.template_id);
      if (!job->cdqa || !job->tpl) throw std::runtime_error("item " + it.item_id + ": no CDQA record or template");
    }
    if (auto r = regen_.find(it.item_id); r != regen_.end()) {
      job->version_no = r->second.first;
      job->review_note = r->second.second;
    }
    ++w->outstanding;
    attempt(std::move(job));
  }

  std::string prompt_for(const Job& j) const {
    const auto& ctx = *j.fw->ctx;
    std::vector<std::string> failures = j.failures;
    if (!j.review_note.empty()) failures.insert(failures.begin(), j.review_note);
    if (j.item.layer == "L2") return drafts::l2_prompt(in_.prompts, ctx, failures, j.attempt);
    if (j.item.layer == "L3") return drafts::l3_prompt(in_.prompts, ctx, *j.cdqa, *j.tpl, *j.fw->l2, failures, j.attempt, &in_.templates);
    return drafts::l4_prompt(in_.prompts, ctx, in_.rules, *j.fw->l2, failures, j.attempt);
  }

  json offline_answer(const Job& j) const {
    const auto& ctx = *j.fw->ctx;
    if (j.item.layer == "L2") return drafts::offline_l2(ctx);
    if (j.item.layer == "L3") return drafts::offline_l3(ctx, *j.cdqa, *j.tpl, in_.rules);
    return drafts::offline_l4(ctx, in_.rules);
  }

  static json image_record(const vlm::EncodedImage& im) {
    return {{"source_sha256", im.source_sha256}, {"pixel_budget", im.pixel_budget}, {"width", im.width},
            {"height", im.height}, {"jpeg_sha256", im.jpeg_sha256}, {"kind", im.source_kind}};
  }

  void attempt(std::unique_ptr<Job> job) {
    if (!http_) {
      db::CachedResponse r;
      r.status = "ok";
      r.content = offline_answer(*job).dump();
      r.server_model = drafts::kOfflineModel;
      job->params = json::object();
      job->image_hashes = json::array();
      handle(std::move(job), r, /*store=*/false);
      return;
    }
    const vlm::ClientConfig& c = cfg();
    const auto& lp = in_.prompts.layer(job->item.layer);
    job->prompt = prompt_for(*job);
    job->params = {{"temperature", c.temperature}, {"seed", c.seed}, {"max_tokens", job->max_tokens > 0 ? job->max_tokens : c.max_tokens},
                   {"image_pixel_budget", o_.image_pixel_budget}, {"schema_name", lp.schema_name}};
    if (!c.extra_body.empty()) job->params["extra_body"] = json::parse(c.extra_body);
    const auto& im = job->fw->images;
    job->image_hashes = json::array({image_record(*im.ego), image_record(*im.road)});
    const std::vector<std::string> image_keys = {
        im.ego->source_sha256 + "@" + std::to_string(im.ego->pixel_budget) + vlm::encoder_key_suffix(),
        (im.road->source_kind == "blank" ? "blank:" + std::to_string(im.road->width) + "x" + std::to_string(im.road->height)
                                         : im.road->source_sha256) + "@" + std::to_string(im.road->pixel_budget) +
            vlm::encoder_key_suffix()};
    const std::string caption2 = job->fw->ctx->frame.roadside_present
                                     ? in_.prompts.image_captions[1]
                                     : "Image 2: no roadside image is paired with this frame (blank).";
    const std::string text = in_.prompts.image_captions[0] + "\n" + caption2 + "\n" + job->prompt;
    job->key = db::request_key(c.model, job->params, text, image_keys);
    if (!o_.refresh || refreshed_.count(job->key))
      if (auto hit = db::lookup_response(db_.conn(), job->key); hit && (hit->status == "ok" || hit->status == "truncated")) {
        ++report_.cache_hits;
        handle(std::move(job), *hit, /*store=*/false);
        return;
      }
    vlm::Request req;
    req.caller_id = job->item.item_id + "#" + std::to_string(job->attempt);
    req.parts = {vlm::text_part(in_.prompts.image_captions[0]), vlm::image_part(vlm::data_url_of(im.ego)),
                 vlm::text_part(caption2), vlm::image_part(vlm::data_url_of(im.road)), vlm::text_part(job->prompt)};
    req.schema_json = lp.schema.dump();
    req.schema_name = lp.schema_name;
    // Every request of a frame starts with its two images: one server prefills them once.
    req.affinity_key = image_keys[0] + "|" + image_keys[1];
    if (job->max_tokens > 0) req.max_tokens = job->max_tokens;
    if (batch_) {
      to_batch(std::move(job), req);
      return;
    }
    const vlm::Ticket t = client_->submit(std::move(req));
    progress_.asked();
    in_flight_[t] = std::move(job);
  }

  // Batch mode: the body the client would POST; the batch output's answer to it, if there is
  // one, is handled as the client's result would be, else the request is the next round's.
  void to_batch(std::unique_ptr<Job> job, const vlm::Request& req) {
    const vlm::Sampling sampling = vlm::sampling_for(cfg(), req);
    drafts::PendingRequest p;
    p.match_id = drafts::batch_match_id(job->item.item_id, job->attempt, job->key);
    p.image_hashes = &job->image_hashes;
    p.item_id = job->item.item_id;
    p.layer = job->item.layer;
    p.attempt = job->attempt;
    p.request_key = job->key;
    // The body (two images inline) is built only when it is written or its hash is stored.
    std::string body;
    const auto& im = job->fw->images;
    const bool pixels = !im.ego->data_url.empty() && !im.road->data_url.empty();  // not known_images()
    if (std::optional<vlm::Result> r = batch_->answer(p)) {
      if (pixels) r->body_sha256 = sha256_hex(vlm::build_chat_body(sampling, req));
      if (r->body_sha256.empty()) throw std::runtime_error(p.match_id + ": no body hash (custom_id without it, images not encoded)");
      r->sampling = sampling;
      answered(std::move(job), std::move(*r));
      return;
    }
    if (batch_->wants_bodies()) {
      if (!pixels) throw std::logic_error("batch export needs the images encoded");
      body = vlm::build_chat_body(sampling, req);
      p.body = &body;
      p.body_sha256 = sha256_hex(body);
    }
    batch_->pending(p);
    ++report_.batch_pending;
    progress_.asked();
    progress_.waiting("request in the batch files");
    --job->fw->outstanding;
    if (job->item.layer == "L2") release_waiting(job->fw, kL2NextRound);
  }

  void on_result(vlm::Result&& r) {
    auto it = in_flight_.find(r.ticket);
    if (it == in_flight_.end()) return;
    std::unique_ptr<Job> job = std::move(it->second);
    in_flight_.erase(it);
    progress_.request_ended(r.attempts, r.status != vlm::ResultStatus::GaveUp && r.http_code > 0);
    if (r.status == vlm::ResultStatus::GaveUp) {
      // Never answered: nothing to store; the item stays undrafted for a rerun.
      ++report_.not_started;
      --job->fw->outstanding;
      progress_.not_started();
      if (job->item.layer == "L2") {
        const auto n = static_cast<int64_t>(job->fw->waiting.size());
        report_.not_started += n;
        progress_.not_started(n);
        job->fw->waiting.clear();
      }
      return;
    }
    answered(std::move(job), std::move(r));
  }

  // A request's final result from the client (or from a batch output line).
  void answered(std::unique_ptr<Job> job, vlm::Result&& r) {
    ++report_.requests_sent;
    db::CachedResponse c;
    c.request_key = job->key;
    c.model = r.sampling.model;
    c.server_model = r.server_model;
    c.params_json = job->params.dump();
    c.prompt_sha256 = r.body_sha256;
    c.image_hashes_json = job->image_hashes.dump();
    c.status = vlm::to_string(r.status);  // GaveUp never gets here: it is not an answer
    c.http_code = r.http_code;
    c.content = r.content;
    c.raw_response = r.raw_body;
    c.attempts = r.attempts;
    c.elapsed_s = r.elapsed_s;
    c.prompt_tokens = r.prompt_tokens;
    c.completion_tokens = r.completion_tokens;
    if (o_.refresh) refreshed_.insert(job->key);
    error_ = r.error;
    handle(std::move(job), c, /*store=*/true);
  }

  drafts::Evaluation evaluate(const Job& j, const std::string& content) const {
    const auto& ctx = *j.fw->ctx;
    if (j.item.layer == "L2") return drafts::evaluate_l2(content, ctx, in_.prompts, in_.rules);
    if (j.item.layer == "L3") return drafts::evaluate_l3(content, ctx, *j.cdqa, *j.tpl, in_.prompts, in_.rules, &in_.templates);
    return drafts::evaluate_l4(content, ctx, in_.prompts, in_.rules);
  }

  // One answer for one attempt: committed together with its cache row, then either kept as the
  // item's version or asked again with its failures stated.
  void handle(std::unique_ptr<Job> job, const db::CachedResponse& r, bool store) {
    const bool answered = r.status == "ok" || r.status == "truncated";
    drafts::Evaluation ev;
    bool cut = false;
    if (answered) ev = evaluate(*job, r.content);
    if (r.status == "truncated") {
      // finish_reason "length" with complete JSON that fits the schema is an answer like any
      // other (recorded as such); an answer really cut off is asked again, once, with room.
      const bool schema_ok = !ev.checks.empty() && ev.checks.front().check == "schema" && ev.checks.front().passed;
      if (schema_ok) {
        ++report_.truncated_accepted;
      } else {
        cut = true;
        ev = drafts::cut_off(job->params.value("max_tokens", 0));
        ev.annotation = {{"unparsed_content", r.content}, {"finish_reason", "length"},
                         {"max_tokens", job->params.value("max_tokens", 0)}};
      }
    }
    const bool grow = cut && !job->length_reask;  // the one re-ask with a larger max_tokens
    const bool keep = answered && (ev.passed() || (job->attempt >= effective_attempts() && !grow));
    db::Transaction tx(db_.conn());
    if (store) db::store_response(db_.conn(), r);
    db::DraftAttempt a{job->item.item_id, job->attempt, job->key,
                       !answered ? r.status : ev.passed() ? "passed" : "failed_checks",
                       json(answered ? ev.failures : std::vector<std::string>{error_}).dump()};
    db::record_attempt(db_.conn(), a);
    std::optional<json> kept;
    if (keep) {
      db::ItemVersion v;
      v.item_id = job->item.item_id;
      v.version_no = job->version_no;
      v.origin = !job->review_note.empty() ? "regenerated" : http_ ? "drafted" : "offline";
      v.content_json = (ev.annotation.is_null() ? json{{"unparsed_content", r.content}} : ev.annotation).dump();
      v.draft_status = ev.passed() ? "passed" : "failed_checks";
      v.attempts = job->attempt;
      v.drafter = http_ ? "http" : "offline";
      v.model = http_ ? cfg().model : drafts::kOfflineModel;
      v.server_model = r.server_model;
      json params = job->params;
      if (r.status == "truncated") params["finish_reason"] = "length";
      v.params_json = params.dump();
      v.prompt_sha256 = http_ ? sha256_hex(job->prompt) : "";
      v.prompts_version = in_.prompts.version + "@" + in_.prompts.sha256.substr(0, 16);
      v.image_hashes_json = job->image_hashes.dump();
      v.request_key = job->key;
      v.author = v.drafter;
      v.checks = ev.checks;
      if (!job->review_note.empty()) db::close_regeneration_request(db_.conn(), job->item.item_id, job->version_no);
      if (db::insert_version(db_.conn(), v)) {
        ++report_.drafted;
        (ev.passed() ? report_.passed : report_.kept_with_failures) += 1;
      }
      kept = json::parse(v.content_json);
    }
    tx.commit();

    FrameWork* w = job->fw;
    if (!answered) {
      progress_.note("drafts: " + job->item.item_id + ": no draft: " + r.status + (error_.empty() ? "" : ": " + error_));
      ++report_.no_draft;
      done_with(w, r.http_code > 0 ? "HTTP " + std::to_string(r.http_code) : r.status);
      // L3/L4 waiting for this L2 stay undrafted; a rerun takes them up.
      if (job->item.layer == "L2") release_waiting(w, kL2NotAnswered);
      return;
    }
    if (!ev.passed()) print_failures(*job, ev);
    if (!keep) {
      ++report_.reasks;
      job->failures = ev.failures;
      ++job->attempt;
      if (grow) {
        const int now = job->params.value("max_tokens", cfg().max_tokens);
        job->max_tokens = o_.max_tokens_after_cut > 0 ? std::max(o_.max_tokens_after_cut, now) : 2 * now;
        job->length_reask = true;
      }
      attempt(std::move(job));
      return;
    }
    done_with(w, ev.passed() ? "" : "checks");
    if (job->item.layer == "L2") {
      if (!ev.passed()) {
        release_waiting(w, kL2Failed);
        return;
      }
      w->l2 = kept;
      std::vector<db::Item> waiting;
      waiting.swap(w->waiting);
      // Past --limit the rest wait for a later run, uncounted like every item beyond it.
      for (const auto& it : waiting)
        if (!limit_reached()) {
          ++started_;
          start_item(w, it);
        }
    }
  }

  int effective_attempts() const { return http_ ? o_.max_attempts : 1; }  // offline drafts are deterministic

  // The first check failures of a run, in the words the re-ask prompt uses.
  void print_failures(const Job& j, const drafts::Evaluation& ev) {
    if (printed_ > o_.print_failures) return;
    if (printed_++ == o_.print_failures) {
      progress_.note("drafts: further check failures are not printed; covlm stats --work DB --failures lists them all");
      return;
    }
    std::string s;
    for (const auto& f : ev.failures) s += (s.empty() ? "" : " | ") + f;
    progress_.note("drafts: " + j.item.item_id + " attempt " + std::to_string(j.attempt) + " failed checks: " + s);
  }

  // The item's outcome: passed ("" reason) or failed for `reason`.
  void done_with(FrameWork* w, const std::string& failed_reason) {
    --w->outstanding;
    if (failed_reason.empty()) progress_.passed();
    else progress_.failed(failed_reason);
  }

  // Frames whose items are all done release their images (the cache keeps what others hold).
  void retire_frames() {
    frames_.erase(std::remove_if(frames_.begin(), frames_.end(),
                                 [](const auto& f) { return f->outstanding == 0 && f->waiting.empty(); }),
                  frames_.end());
    cache_.release_unused();
  }

  const DraftOptions& o_;
  const Inputs& in_;
  db::WorkDb& db_;
  DraftReport& report_;
  bool http_;
  drafts::BatchHooks* batch_;
  bool online_;  // http over a client (not batch)
  Progress progress_;
  std::unique_ptr<vlm::VlmClient> client_;
  vlm::ImageCache cache_;
  std::deque<std::unique_ptr<FrameWork>> frames_;
  std::map<vlm::Ticket, std::unique_ptr<Job>> in_flight_;
  std::set<std::string> refreshed_;
  std::map<std::string, std::pair<int, std::string>> regen_;  // item -> new version number, review note
  std::string error_;
  int64_t started_ = 0;
  int printed_ = 0;

 public:
  size_t encodings() const { return cache_.encode_count(); }
};

}  // namespace

bool too_many_failed(const DraftReport& r, double max_fail_share) {
  if (r.drafted == 0) return false;
  return r.passed == 0 || static_cast<double>(r.kept_with_failures) > max_fail_share * static_cast<double>(r.drafted);
}

DraftReport run_drafts(const DraftOptions& o) {
  const auto t0 = Clock::now();
  const Inputs in = load_inputs(o);
  // Each answer is its own transaction; NORMAL keeps every commit across a killed process (WAL)
  // without an fsync per answer.
  db::WorkDb db(o.work_db, db::Durability::Normal);
  if (db.frames().empty()) throw std::runtime_error(o.work_db.string() + ": no key frames: run the rule stages first");
  {
    db::Transaction tx(db.conn());
    db.set_meta("prompts_version", in.prompts.version);
    db.set_meta("prompts_sha256", in.prompts.sha256);
    db.set_meta("drafter", o.drafter);
    db.set_meta("draft_model", o.drafter == "http" ? o.client.model : drafts::kOfflineModel);
    tx.commit();
  }
  DraftReport report;
  Drafter d(o, in, db, report);
  d.run();
  report.image_encodings = d.encodings();
  report.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return report;
}

CheckStageReport run_check_stage(const DraftOptions& o) {
  const Inputs in = load_inputs(o);
  db::WorkDb db(o.work_db, db::Durability::Normal);
  CheckStageReport rep;
  std::map<std::string, std::unique_ptr<FrameContext>> contexts;
  std::map<std::string, FrameRecord> frames;
  for (auto& f : db.frames()) frames[f.sample_id] = f;
  std::map<std::string, db::Item> items;
  for (auto& it : db::items(db.conn())) items[it.item_id] = it;
  db::Transaction tx(db.conn());
  for (const auto& v : db::current_versions(db.conn())) {
    const db::Item& it = items.at(v.item_id);
    auto& ctx = contexts[it.sample_id];
    if (!ctx) ctx = load_frame_context(db, frames.at(it.sample_id));
    const CdqaItem* item = nullptr;
    for (const auto& c : ctx->cdqa)
      if (c.template_id == it.template_id) item = &c;
    // Whatever a stored version holds (a model's odd types, a hand edit), the recheck reports
    // it as failed checks; it never stops the stage.
    const json a = json::parse(v.content_json, nullptr, false);
    const drafts::Evaluation ev =
        drafts::recheck(it.layer, a, *ctx, item, in.templates.find(it.template_id), in.prompts, in.rules, &in.templates);
    const std::string status = ev.passed() ? "passed" : "failed_checks";
    bool same = status == v.draft_status && ev.checks.size() == v.checks.size();
    for (size_t i = 0; same && i < ev.checks.size(); ++i)
      same = ev.checks[i].check == v.checks[i].check && ev.checks[i].passed == v.checks[i].passed &&
             ev.checks[i].messages == v.checks[i].messages;
    if (!same) {
      db::replace_checks(db.conn(), v.version_id, ev.checks, status);
      ++rep.changed;
    }
    ++rep.versions;
    rep.passed += ev.passed() ? 1 : 0;
    if (contexts.size() > 256) contexts.clear();
  }
  tx.commit();
  return rep;
}

}  // namespace covlm
