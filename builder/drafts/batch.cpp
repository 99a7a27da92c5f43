#include "builder/drafts/batch.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <tuple>

#include <nlohmann/json.hpp>

#include "builder/drafts/batch_hooks.h"
#include "builder/drafts/encoded_image_store.h"
#include "builder/layers/layer.h"
#include "builder/util/sha256.h"
#include "builder/vlm/chat_reply.h"
#include "covlm/version.h"
#include "db/drafts_db.h"
#include "db/request_cache.h"
#include "db/work_db.h"
#include "db/writer_lock.h"

namespace covlm::drafts {

std::string batch_match_id(const std::string& item_id, int attempt, const std::string& request_key) {
  return item_id + "#" + std::to_string(attempt) + "#" + request_key;
}

std::string batch_custom_id(const std::string& match_id, const std::string& body_sha256) {
  return "covlm-" + sha256_hex(match_id + "#" + body_sha256).substr(0, 48);
}

bool is_hashed_custom_id(const std::string& custom_id) { return custom_id.find('#') == std::string::npos; }

std::pair<std::string, std::string> split_custom_id(const std::string& custom_id) {
  size_t hashes = 0;
  for (char c : custom_id) hashes += c == '#';
  if (hashes < 3) return {custom_id, ""};
  const size_t at = custom_id.rfind('#');
  return {custom_id.substr(0, at), custom_id.substr(at + 1)};
}

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr const char* kOptionsMeta = "batch_request_options";
// The records of the images export-batch encoded (source hash, budget, size, JPEG hash), by
// key: import-batch knows from them what was sent without decoding and encoding again.
constexpr const char* kImagesMeta = "batch_image_records";
// The copies of every export's manifest kept beside the work database (absolute paths, in
// order): import-batch matches a hashed custom_id back to its request through their lists.
constexpr const char* kManifestsMeta = "batch_manifests";

std::string image_key(const json& r) {
  return r.value("kind", "") == "blank"
             ? "blank:" + std::to_string(r.value("width", 0)) + "x" + std::to_string(r.value("height", 0))
             : r.value("source_sha256", "") + "@" + std::to_string(r.value("pixel_budget", int64_t{0}));
}

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// What shapes a request (and so its key): import-batch must walk with exactly these.
std::vector<std::string> layer_names(const std::vector<Layer>& layers) {
  std::vector<std::string> out;
  for (const Layer l : layers) out.emplace_back(layer_name(l));
  return out;
}

json options_json(const DraftOptions& d) {
  const vlm::ClientConfig& c = d.client;
  return {{"model", c.model},
          {"temperature", c.temperature},
          {"seed", c.seed},
          {"max_tokens", c.max_tokens},
          {"extra_body", c.extra_body},
          {"image_pixel_budget", d.image_pixel_budget},
          {"max_attempts", d.max_attempts},
          {"max_tokens_after_cut", d.max_tokens_after_cut},
          {"layers", layer_names(d.layers)},
          {"prompts_file", d.prompts_file.string()},
          {"rules_file", d.rules_file.string()},
          {"templates_dir", d.templates_dir.string()}};
}

std::string db_meta(const fs::path& work_db, const char* key) {
  db::WorkDb db(work_db);
  return db.meta(key).value_or("");
}


// ---- export ----------------------------------------------------------------------------------

class ShardWriter : public BatchHooks {
 public:
  ShardWriter(fs::path dir, int64_t shard_size, vlm::EncodedStore* store)
      : dir_(std::move(dir)), shard_size_(shard_size), store_(store) {}

  std::optional<vlm::Result> answer(const PendingRequest&) override { return std::nullopt; }
  vlm::EncodedStore* image_store() override { return store_; }

  void pending(const PendingRequest& p) override {
    if (!out_.is_open()) open();
    // The body goes in as the client's bytes: re-serialising it could reorder or re-escape.
    const std::string custom_id = batch_custom_id(p.match_id, p.body_sha256);
    const std::string head = "{\"custom_id\":" + json(custom_id).dump() + ",\"method\":\"POST\",\"url\":\"" +
                             kBatchUrl + "\",\"body\":";
    out_ << head << *p.body << "}\n";
    hash_->update(head);
    hash_->update(*p.body);
    hash_->update("}\n");
    if (!out_) throw std::runtime_error(part_.string() + ": cannot write (disk full?)");
    ++cur_.requests;
    cur_.bytes += static_cast<int64_t>(head.size() + p.body->size() + 2);
    if (p.image_hashes)
      for (const auto& r : *p.image_hashes) images_[image_key(r)] = r;
    // The manifest's list of requests goes to a file as it grows: memory stays bounded by one
    // frame's work, however many requests there are.
    if (!list_.is_open()) list_.open(dir_ / ".requests.part", std::ios::binary | std::ios::trunc);
    list_ << (listed_++ ? ",\n  " : "  ")
          << json{{"custom_id", custom_id}, {"item_id", p.item_id}, {"layer", p.layer}, {"attempt", p.attempt},
                  {"request_key", p.request_key}, {"body_sha256", p.body_sha256}, {"shard", cur_.file}}
                 .dump();
    if (!list_) throw std::runtime_error((dir_ / ".requests.part").string() + ": cannot write");
    ++by_layer_[p.layer];
    if (cur_.requests >= shard_size_) close();
  }

  void close() {
    if (!out_.is_open()) return;
    out_.close();
    if (out_.fail()) throw std::runtime_error(part_.string() + ": cannot write (disk full?)");
    const fs::path final_path = dir_ / cur_.file;
    fs::rename(part_, final_path);
    cur_.sha256 = hash_->hex();
    shards_.push_back(cur_);
  }

  const std::vector<BatchShard>& shards() const { return shards_; }
  int64_t listed() const { return listed_; }
  // Writes the manifest: `head` (an object) with the list of requests as its last member.
  void write_manifest(const json& head, const fs::path& file) {
    std::ofstream m(file, std::ios::binary | std::ios::trunc);
    std::string text = head.dump(1);
    text.pop_back();  // the closing brace
    while (!text.empty() && text.back() == '\n') text.pop_back();
    m << text << ",\n \"requests\": [\n";
    if (list_.is_open()) {
      list_.close();
      std::ifstream in(dir_ / ".requests.part", std::ios::binary);
      m << in.rdbuf();
    }
    m << "\n ]\n}\n";
    m.close();
    if (m.fail()) throw std::runtime_error(file.string() + ": cannot write");
    fs::remove(dir_ / ".requests.part");
  }
  const json& images() const { return images_; }
  int64_t count(const std::string& layer) const {
    const auto it = by_layer_.find(layer);
    return it == by_layer_.end() ? 0 : it->second;
  }

 private:
  void open() {
    char name[64];
    std::snprintf(name, sizeof name, "requests-%05zu.jsonl", shards_.size() + 1);
    cur_ = BatchShard{name, 0, 0, ""};
    part_ = dir_ / (cur_.file + ".part");
    hash_ = std::make_unique<Sha256Stream>();
    out_.open(part_, std::ios::binary | std::ios::trunc);
    if (!out_) throw std::runtime_error(part_.string() + ": cannot create");
  }

  fs::path dir_;
  int64_t shard_size_;
  vlm::EncodedStore* store_;
  std::ofstream out_;
  // Of the shard as it is written: reading 100 MB back per shard would double the I/O.
  std::unique_ptr<Sha256Stream> hash_;
  fs::path part_;
  BatchShard cur_;
  std::vector<BatchShard> shards_;
  std::ofstream list_;
  int64_t listed_ = 0;
  json images_ = json::object();
  std::map<std::string, int64_t> by_layer_;
};

// ---- import ----------------------------------------------------------------------------------

struct Answer {
  std::string where;  // FILE:LINE
  vlm::Result result;
};

bool is_error(const vlm::Result& r) {
  return r.status != vlm::ResultStatus::Ok && r.status != vlm::ResultStatus::Truncated;
}

// One line of a batch output or error file, as the online client would have delivered the
// answer: the OpenAI shape {custom_id, response: {status_code, body}, error}, the error-file
// shape {custom_id, response: null, error: {code, message}}, and a response that is the bare
// chat completion (some engines' output).
enum class LineKind { Answer, Request, Malformed };

LineKind parse_line(const std::string& text, const std::string& where, std::string& custom_id, vlm::Result& r,
                    std::string& problem) {
  const json line = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!line.is_object()) {
    problem = "not a JSON object (a line cut off by an interrupted download?)";
    return LineKind::Malformed;
  }
  const auto id = line.find("custom_id");
  if (id == line.end() || !id->is_string() || id->get<std::string>().empty()) {
    problem = "field 'custom_id' is missing or not a non-empty string";
    return LineKind::Malformed;
  }
  custom_id = id->get<std::string>();
  const auto response = line.find("response");
  const auto error = line.find("error");
  const bool has_response = response != line.end() && response->is_object();
  const bool has_error = error != line.end() && error->is_object();
  if (!has_response && !has_error) {
    if (line.contains("body") && line.contains("method")) return LineKind::Request;
    problem = "neither 'response' nor 'error' is an object";
    return LineKind::Malformed;
  }
  r = vlm::Result{};
  r.caller_id = custom_id;
  r.attempts = 1;
  r.endpoint = "batch";
  if (!has_response) {
    const json& e = *error;
    const std::string code = e.contains("code") && e["code"].is_string() ? e["code"].get<std::string>() : "";
    const std::string message = e.contains("message") && e["message"].is_string() ? e["message"].get<std::string>() : e.dump();
    r.status = vlm::ResultStatus::TransportError;
    r.raw_body = e.dump();
    r.error = "batch error in " + where + (code.empty() ? "" : " (" + code + ")") + ": " + message;
    return LineKind::Answer;
  }
  const json* body = nullptr;
  long status = 200;
  if (const auto b = response->find("body"); b != response->end()) {
    const auto sc = response->find("status_code");
    if (sc == response->end() || !sc->is_number_integer()) {
      problem = "field 'response.status_code' is missing or not an integer";
      return LineKind::Malformed;
    }
    status = sc->get<long>();
    body = &*b;
  } else {
    body = &*response;  // the bare chat completion
  }
  r.http_code = status;
  r.raw_body = body->is_string() ? body->get<std::string>() : body->dump();
  if (status >= 200 && status < 300) {
    vlm::ChatReply reply;
    const std::string bad = vlm::parse_chat_reply(r.raw_body, reply);
    if (!bad.empty()) {
      r.status = vlm::ResultStatus::BadResponse;
      r.error = "HTTP " + std::to_string(status) + " in " + where + ": " + bad;
      return LineKind::Answer;
    }
    r.status = reply.finish_reason == "length" ? vlm::ResultStatus::Truncated : vlm::ResultStatus::Ok;
    r.content = std::move(reply.content);
    r.finish_reason = std::move(reply.finish_reason);
    r.server_model = std::move(reply.model);
    r.reasoning_content = std::move(reply.reasoning_content);
    r.prompt_tokens = reply.prompt_tokens;
    r.completion_tokens = reply.completion_tokens;
    if (r.status == vlm::ResultStatus::Truncated) r.error = "finish_reason \"length\": the reply hit max_tokens";
    return LineKind::Answer;
  }
  r.status = vlm::ResultStatus::HttpError;
  r.error = "HTTP " + std::to_string(status) + " in " + where + ": " + vlm::parse_error_message(r.raw_body);
  return LineKind::Answer;
}

class AnswerPool : public BatchHooks {
 public:
  explicit AnswerPool(const std::map<std::string, std::string>& sample_of_item) : sample_of_item_(sample_of_item) {}

  // Returns false for a duplicate (kept: the answer, when the earlier line was an error).
  bool add(const std::string& match_id, Answer a) {
    const std::string item = match_id.substr(0, match_id.find('#'));
    if (auto it = sample_of_item_.find(item); it != sample_of_item_.end()) samples_.insert(it->second);
    auto [at, fresh] = answers_.try_emplace(match_id, std::move(a));
    if (fresh) return true;
    if (is_error(at->second.result) && !is_error(a.result)) at->second = std::move(a);
    return false;
  }
  bool contains(const std::string& match_id) const { return answers_.count(match_id) > 0; }
  size_t size() const { return answers_.size(); }

  bool wants_frame(const std::string& sample_id) const override { return samples_.count(sample_id) > 0; }
  std::optional<vlm::Result> answer(const PendingRequest& p) override {
    const auto it = answers_.find(p.match_id);
    if (it == answers_.end()) return std::nullopt;
    vlm::Result r = std::move(it->second.result);
    answers_.erase(it);
    ++used_;
    if (is_error(r)) ++errors_;
    return r;
  }
  bool wants_bodies() const override { return false; }
  std::vector<vlm::EncodedImage> known_images() const override { return known_; }
  void set_known(std::vector<vlm::EncodedImage> k) { known_ = std::move(k); }
  void pending(const PendingRequest&) override {}

  // What the walk did not ask for.
  std::map<std::string, Answer> take_left() {
    samples_.clear();
    return std::exchange(answers_, {});
  }
  int64_t used() const { return used_; }
  int64_t errors() const { return errors_; }

 private:
  const std::map<std::string, std::string>& sample_of_item_;
  std::map<std::string, Answer> answers_;
  std::set<std::string> samples_;
  std::vector<vlm::EncodedImage> known_;
  int64_t used_ = 0, errors_ = 0;
};

std::vector<fs::path> input_files(const std::vector<fs::path>& inputs) {
  std::vector<fs::path> out;
  for (const auto& in : inputs) {
    if (fs::is_directory(in)) {
      std::vector<fs::path> here;
      for (const auto& e : fs::directory_iterator(in))
        if (e.is_regular_file() && e.path().extension() == ".jsonl") here.push_back(e.path());
      std::sort(here.begin(), here.end());
      if (here.empty()) throw std::runtime_error(in.string() + ": no .jsonl files in this folder");
      out.insert(out.end(), here.begin(), here.end());
    } else if (fs::is_regular_file(in)) {
      out.push_back(in);
    } else {
      throw std::runtime_error(in.string() + ": no such file or folder (expected a batch output JSONL file)");
    }
  }
  return out;
}

// custom_id -> (match id, body SHA-256) of every hashed custom_id in the manifests the work
// database recorded. A manifest that is gone is named once in the log: its round's lines then
// match nothing.
std::map<std::string, std::pair<std::string, std::string>> manifest_requests(const fs::path& work_db, FILE* log) {
  std::map<std::string, std::pair<std::string, std::string>> out;
  const json paths = json::parse(db_meta(work_db, kManifestsMeta), nullptr, false);
  if (!paths.is_array()) return out;
  for (const auto& p : paths) {
    if (!p.is_string()) continue;
    const fs::path file = p.get<std::string>();
    std::ifstream in(file, std::ios::binary);
    const json m = in ? json::parse(in, nullptr, false) : json();
    if (!m.is_object() || !m.contains("requests") || !m["requests"].is_array()) {
      if (log)
        std::fprintf(log, "import-batch: %s (an export's manifest, recorded in %s) is %s: the custom_ids of that round match nothing\n",
                     file.string().c_str(), work_db.string().c_str(), in ? "not a manifest" : "gone");
      continue;
    }
    for (const auto& r : m["requests"]) {
      const std::string id = r.value("custom_id", "");
      if (id.empty() || !is_hashed_custom_id(id)) continue;
      out[id] = {batch_match_id(r.value("item_id", ""), r.value("attempt", 0), r.value("request_key", "")),
                 r.value("body_sha256", "")};
    }
  }
  return out;
}

void add_totals(DraftReport& to, const DraftReport& r) {
  to.items = std::max(to.items, r.items);
  to.drafted += r.drafted;
  to.passed += r.passed;
  to.kept_with_failures += r.kept_with_failures;
  to.no_draft += r.no_draft;
  to.requests_sent += r.requests_sent;
  to.cache_hits += r.cache_hits;
  to.reasks += r.reasks;
  to.truncated_accepted += r.truncated_accepted;
  to.image_encodings += r.image_encodings;
  to.batch_pending = r.batch_pending;  // of the last pass: what the next export will ask
  to.blocked = r.blocked;
  to.waiting_for_failed_l2 = r.waiting_for_failed_l2;
  to.summary = r.summary;  // of the last pass
  to.seconds += r.seconds;
}

}  // namespace

DraftOptions recorded_batch_options(const fs::path& work_db) {
  if (!fs::exists(work_db)) throw std::runtime_error(work_db.string() + ": no such work database");
  const std::string text = db_meta(work_db, kOptionsMeta);
  if (text.empty())
    throw std::runtime_error(work_db.string() + ": no batch request options recorded: run covlm drafts export-batch first");
  const json j = json::parse(text, nullptr, false);
  if (!j.is_object()) throw std::runtime_error(work_db.string() + ": meta '" + kOptionsMeta + "' is not a JSON object");
  DraftOptions d;
  try {
    d.drafter = "http";
    d.work_db = work_db;
    d.client.model = j.at("model").get<std::string>();
    d.client.temperature = j.at("temperature").get<double>();
    d.client.seed = j.at("seed").get<int64_t>();
    d.client.max_tokens = j.at("max_tokens").get<int>();
    d.client.extra_body = j.at("extra_body").get<std::string>();
    d.image_pixel_budget = j.at("image_pixel_budget").get<int64_t>();
    d.max_attempts = j.at("max_attempts").get<int>();
    d.max_tokens_after_cut = j.at("max_tokens_after_cut").get<int>();
    d.layers.clear();
    for (const auto& name : j.at("layers").get<std::vector<std::string>>()) {
      const auto l = parse_layer(name);
      if (!l) throw std::runtime_error(work_db.string() + ": meta '" + kOptionsMeta + "': unknown layer '" + name + "'");
      d.layers.push_back(*l);
    }
    d.prompts_file = j.at("prompts_file").get<std::string>();
    d.rules_file = j.at("rules_file").get<std::string>();
    d.templates_dir = j.at("templates_dir").get<std::string>();
  } catch (const json::exception& e) {
    throw std::runtime_error(work_db.string() + ": meta '" + kOptionsMeta + "': " + e.what());
  }
  if (const std::string root = db_meta(work_db, "spd_root"); !root.empty()) d.spd_root = root;
  return d;
}

BatchExportReport export_batch(const BatchExportOptions& o) {
  const auto t0 = Clock::now();
  if (o.shard_size < 1) throw std::invalid_argument("shard size must be at least 1");
  if (o.drafts.client.model.empty()) throw std::invalid_argument("export-batch needs the model name (--model)");
  if (fs::exists(o.out_dir) && !(fs::is_directory(o.out_dir) && fs::is_empty(o.out_dir)))
    throw std::runtime_error(o.out_dir.string() + ": exists and is not an empty folder (each round gets its own)");
  // One writer per work database, as for covlm build (the walk writes replayed drafts).
  const db::WriterLock lock(o.drafts.work_db, /*wait=*/false);
  // Everything is written into a staging folder renamed at the end: a killed export leaves
  // no folder that looks finished.
  fs::path stage = o.out_dir;
  stage += ".partial";
  fs::remove_all(stage);
  fs::create_directories(stage);

  DraftOptions d = o.drafts;
  d.drafter = "http";
  {
    db::WorkDb db(d.work_db, db::Durability::Normal);
    db::Transaction tx(db.conn());
    db.set_meta(kOptionsMeta, options_json(d).dump());
    tx.commit();
  }
  // Every round shows the images of the frames it asks about: the first encodes them, later
  // ones read them back from beside the work database.
  EncodedImageStore store(encoded_images_dir(d.work_db), d.log);
  ShardWriter writer(stage, o.shard_size, &store);
  d.batch = &writer;
  BatchExportReport rep;
  rep.drafts = run_drafts(d);
  writer.close();
  {
    db::WorkDb db(d.work_db, db::Durability::Normal);
    json images = json::parse(db.meta(kImagesMeta).value_or("{}"), nullptr, false);
    if (!images.is_object()) images = json::object();
    for (const auto& [k, v] : writer.images().items()) images[k] = v;
    db::Transaction tx(db.conn());
    db.set_meta(kImagesMeta, images.dump());
    tx.commit();
  }
  rep.shards = writer.shards();
  rep.images_from_store = store.loaded();
  rep.images_rewritten = store.ignored();
  rep.requests = writer.listed();
  rep.l2 = writer.count("L2");
  rep.l3 = writer.count("L3");
  rep.l4 = writer.count("L4");

  json shards = json::array();
  for (const auto& s : rep.shards)
    shards.push_back({{"file", s.file}, {"requests", s.requests}, {"bytes", s.bytes}, {"sha256", s.sha256}});
  std::string prompts_version, prompts_sha256;
  {
    db::WorkDb db(d.work_db);
    prompts_version = db.meta("prompts_version").value_or("");
    prompts_sha256 = db.meta("prompts_sha256").value_or("");
  }
  const json manifest = {
      {"format", kBatchFormat},
      {"toolkit_version", kToolkitVersion},
      {"work_db", fs::absolute(d.work_db).string()},
      {"url", kBatchUrl},
      {"model", d.client.model},
      {"request_options", options_json(d)},
      {"prompts_version", prompts_version},
      {"prompts_sha256", prompts_sha256},
      {"counts",
       {{"requests", rep.requests}, {"L2", rep.l2}, {"L3", rep.l3}, {"L4", rep.l4},
        {"waiting_for_l2", rep.drafts.blocked}, {"waiting_for_failed_l2", rep.drafts.waiting_for_failed_l2},
        {"drafted_from_cache", rep.drafts.drafted}}},
      {"shards", shards}};
  writer.write_manifest(manifest, stage / "manifest.json");
  if (fs::exists(o.out_dir)) fs::remove(o.out_dir);  // empty (checked above)
  fs::rename(stage, o.out_dir);
  rep.manifest = o.out_dir / "manifest.json";
  {
    // A copy of the manifest stays beside the work database, so the round's folder may be
    // removed once its files are uploaded: import-batch matches the answers through the copy.
    const fs::path kept_dir = fs::path(d.work_db.string() + ".batch-manifests");
    fs::create_directories(kept_dir);
    const std::string out_abs = fs::absolute(o.out_dir).lexically_normal().string();
    const fs::path kept = kept_dir / (o.out_dir.filename().string() + "-" + sha256_hex(out_abs).substr(0, 12) + ".json");
    fs::copy_file(rep.manifest, kept, fs::copy_options::overwrite_existing);
    db::WorkDb db(d.work_db, db::Durability::Normal);
    json manifests = json::parse(db.meta(kManifestsMeta).value_or("[]"), nullptr, false);
    if (!manifests.is_array()) manifests = json::array();
    const std::string kept_path = fs::absolute(kept).lexically_normal().string();
    if (std::find(manifests.begin(), manifests.end(), kept_path) == manifests.end()) manifests.push_back(kept_path);
    db::Transaction tx(db.conn());
    db.set_meta(kManifestsMeta, manifests.dump());
    tx.commit();
  }
  rep.seconds = since(t0);
  return rep;
}

BatchImportReport import_batch(const BatchImportOptions& o) {
  const auto t0 = Clock::now();
  DraftOptions d = recorded_batch_options(o.work_db);
  const db::WriterLock lock(o.work_db, /*wait=*/false);
  if (!o.spd_root.empty()) d.spd_root = o.spd_root;
  d.log = o.log;
  const std::vector<fs::path> files = input_files(o.inputs);

  std::map<std::string, std::string> sample_of_item;
  {
    db::WorkDb db(o.work_db);
    for (const auto& it : db::items(db.conn())) sample_of_item[it.item_id] = it.sample_id;
  }
  BatchImportReport rep;
  auto problem = [&](const std::string& what) {
    rep.problems.push_back(what);
    if (o.log && static_cast<int>(rep.problems.size()) <= o.print_problems) std::fprintf(o.log, "import-batch: %s\n", what.c_str());
  };
  std::set<std::string> seen;  // custom_ids of this import: a second line for one is a duplicate
  // Read when the first hashed custom_id comes (an import of older files never needs them).
  std::optional<std::map<std::string, std::pair<std::string, std::string>>> by_custom_id;
  AnswerPool pool(sample_of_item);
  {
    db::WorkDb db(o.work_db);
    const json images = json::parse(db.meta(kImagesMeta).value_or("{}"), nullptr, false);
    std::vector<vlm::EncodedImage> known;
    if (images.is_object())
      for (const auto& [k, r] : images.items()) {
        vlm::EncodedImage im;
        im.source_kind = r.value("kind", "");
        im.source_sha256 = r.value("source_sha256", "");
        im.pixel_budget = r.value("pixel_budget", int64_t{0});
        im.width = r.value("width", 0);
        im.height = r.value("height", 0);
        im.jpeg_sha256 = r.value("jpeg_sha256", "");
        known.push_back(std::move(im));
      }
    pool.set_known(std::move(known));
  }
  // A pass drafts with the answers read so far; reading at most this many lines per pass keeps
  // memory bounded by it, not by the whole batch (the answers are text: a few KB each).
  constexpr size_t kLinesPerPass = 20000;
  auto pass = [&] {
    if (pool.size() == 0) return;
    const int64_t used0 = pool.used(), errors0 = pool.errors();
    DraftOptions dp = d;
    dp.batch = &pool;
    add_totals(rep.drafts, run_drafts(dp));
    rep.imported += pool.used() - used0;
    rep.answer_errors += pool.errors() - errors0;
    // Lines the walk did not ask for: answered before (the cache holds their request's
    // answer), or no pending request has their custom_id.
    db::WorkDb db(o.work_db);
    for (auto& [id, a] : pool.take_left()) {
      const size_t h = id.rfind('#');  // a match id: item#attempt#key
      const std::string key = h == std::string::npos ? "" : id.substr(h + 1);
      const auto hit = key.empty() ? std::nullopt : db::lookup_response(db.conn(), key);
      if (hit && (hit->status == "ok" || hit->status == "truncated")) {
        ++rep.already_imported;
      } else {
        ++rep.unknown;
        problem(a.where + ": custom_id '" + id + "' matches no pending request of this work database" +
                (sample_of_item.count(id.substr(0, id.find('#'))) ? " (its item is drafted or waits for an earlier round)"
                                                                  : " (no such item)"));
      }
    }
  };
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    if (!in) throw std::runtime_error(f.string() + ": cannot read");
    ++rep.files;
    int64_t no = 0, requests = 0;
    for (std::string text; std::getline(in, text);) {
      ++no;
      if (text.empty() || text == "\r") continue;
      ++rep.lines;
      const std::string where = f.filename().string() + ":" + std::to_string(no);
      std::string id, why;
      vlm::Result r;
      switch (parse_line(text, where, id, r, why)) {
        case LineKind::Malformed:
          ++rep.malformed;
          problem(where + ": " + why);
          continue;
        case LineKind::Request:
          ++requests;
          continue;
        case LineKind::Answer:
          break;
      }
      std::string match, body_sha;
      if (is_hashed_custom_id(id)) {
        if (!by_custom_id) by_custom_id = manifest_requests(o.work_db, o.log);
        const auto m = by_custom_id->find(id);
        if (m == by_custom_id->end()) {
          ++rep.unknown;
          problem(where + ": custom_id '" + id + "' is in no export manifest recorded in " + o.work_db.string() +
                  " (a round of another database, or its folder was removed)");
          continue;
        }
        std::tie(match, body_sha) = m->second;
      } else {
        std::tie(match, body_sha) = split_custom_id(id);
      }
      r.body_sha256 = body_sha;
      id = match;
      if (!seen.insert(id).second) {
        ++rep.duplicates;
        problem(where + ": custom_id '" + id + "' appears a second time in this import");
        if (!pool.contains(id)) continue;  // the first was used in an earlier pass
      }
      pool.add(id, Answer{where, std::move(r)});
      if (pool.size() >= kLinesPerPass) pass();
    }
    if (requests > 0) {
      rep.lines -= requests;
      if (requests == no) {
        ++rep.skipped_input_files;
        if (o.log) std::fprintf(o.log, "import-batch: %s: a request file (export-batch's), not an output: skipped\n", f.string().c_str());
      } else {
        problem(f.filename().string() + ": " + std::to_string(requests) + " request line(s) among the answers: skipped");
      }
    }
  }
  pass();
  rep.seconds = since(t0);
  return rep;
}

}  // namespace covlm::drafts
