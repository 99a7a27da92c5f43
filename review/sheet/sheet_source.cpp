#include "review/sheet/sheet_source.h"

#include "builder/layers/annotated_views.h"

#include <algorithm>
#include <cstdlib>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <fstream>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <utility>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "builder/checks/checks.h"
#include "builder/paths.h"
#include "db/drafts_db.h"
#include "review/sheet/offscreen.h"
#include "review/sheet/sheet_history.h"

namespace covlm::review {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::optional<BoxSource> box_source(SourceView s) {
  switch (s) {
    case SourceView::Both: return BoxSource::Both;
    case SourceView::EgoOnly: return BoxSource::EgoOnly;
    case SourceView::InfraOnly: return BoxSource::InfraOnly;
    case SourceView::Unmatched: return std::nullopt;
  }
  return std::nullopt;
}

// 2d_box values as numbers, or as numeric strings (some SPD exports quote them).
std::optional<double> number_of(const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) return std::nullopt;
  if (it->is_number()) return it->get<double>();
  if (it->is_string()) {
    try {
      return std::stod(it->get<std::string>());
    } catch (const std::exception&) {
      return std::nullopt;
    }
  }
  return std::nullopt;
}

// token -> 2d_box of one side's label file; a missing or unreadable file is a problem line, not
// an error: the sheet is still worth showing without boxes.
std::map<std::string, cv::Rect2f> read_label_boxes(const fs::path& file, std::vector<std::string>& problems) {
  std::map<std::string, cv::Rect2f> out;
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    problems.push_back("no label file " + file.string());
    return out;
  }
  json labels;
  try {
    labels = json::parse(in);
  } catch (const json::exception& e) {
    problems.push_back(file.string() + ": " + e.what());
    return out;
  }
  if (!labels.is_array()) {
    problems.push_back(file.string() + ": expected an array of labels");
    return out;
  }
  for (const json& l : labels) {
    if (!l.is_object() || !l.contains("token") || !l["token"].is_string()) continue;
    auto box = l.find("2d_box");
    if (box == l.end() || !box->is_object()) continue;
    const auto x0 = number_of(*box, "xmin"), y0 = number_of(*box, "ymin");
    const auto x1 = number_of(*box, "xmax"), y1 = number_of(*box, "ymax");
    if (!x0 || !y0 || !x1 || !y1 || *x1 <= *x0 || *y1 <= *y0) continue;
    out[l["token"].get<std::string>()] =
        cv::Rect2f(static_cast<float>(*x0), static_cast<float>(*y0), static_cast<float>(*x1 - *x0),
                   static_cast<float>(*y1 - *y0));
  }
  return out;
}

// A JPEG ends with the EOI marker (FF D9); entropy-coded data never holds FF D9, so its absence
// near the end means the file was cut off. libjpeg decodes such a file anyway, grey from the cut
// on, and only warns ("Premature end of JPEG file") without naming it.
bool truncated_jpeg(const std::vector<uchar>& bytes) {
  if (bytes.size() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8) return false;
  const size_t from = bytes.size() > 256 ? bytes.size() - 256 : 2;
  for (size_t i = bytes.size() - 1; i > from; --i)
    if (bytes[i - 1] == 0xFF && bytes[i] == 0xD9) return false;
  return true;
}

// `problem` says why there is no picture: "missing: PATH" or "unreadable: PATH (why)".
cv::Mat decode_image(const fs::path& file, std::string& problem, uint64_t& decoded) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) {
    problem = "missing: " + file.string();
    return {};
  }
  std::vector<uchar> bytes;
  {
    std::ifstream in(file, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof()) {
      problem = "unreadable: " + file.string() + " (read error)";
      return {};
    }
  }
  if (bytes.empty()) {
    problem = "unreadable: " + file.string() + " (empty file)";
    return {};
  }
  if (truncated_jpeg(bytes)) {
    problem = "unreadable: " + file.string() + " (truncated JPEG: no end-of-image marker)";
    return {};
  }
  cv::Mat m;
  try {
    m = cv::imdecode(bytes, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    problem = "unreadable: " + file.string() + " (" + e.what() + ")";
    return {};
  }
  if (m.empty()) {
    problem = "unreadable: " + file.string() + " (not a decodable image)";
    return {};
  }
  ++decoded;
  return m;
}

// The views the model is shown, drawn from the images already decoded. A missing calibration or
// label file is a problem line: the sheet then shows the raw images with boxes.
void add_annotated_views(FrameSheetInputs& in, const fs::path& spd_root, const FrameRecord& fr, const Rules* rules) {
  if (!rules || !rules->views.enabled || in.ego.empty()) return;
  const auto objects = view_objects(*in.context);
  try {
    const auto ego = views::read_side_files(spd_root, true, fr.vehicle_frame);
    in.ego_view = views::draw_annotated_view(in.ego, views::view_boxes(objects, ego, true, in.ego.size(), rules->views), rules->views);
    if (!in.roadside.empty()) {
      const auto road = views::read_side_files(spd_root, false, fr.infra_frame);
      in.roadside_view =
          views::draw_annotated_view(in.roadside, views::view_boxes(objects, road, false, in.roadside.size(), rules->views), rules->views);
    }
  } catch (const std::exception& e) {
    in.ego_view.release();
    in.roadside_view.release();
    in.problems.push_back(std::string("annotated views: ") + e.what());
  }
}

// Rule answers name objects by their neutral tokens (O#); the sheet shows released ids.
json to_released(const FrameContext& ctx, const json& v) {
  if (v.is_string()) {
    if (const auto* o = ctx.by_token(v.get<std::string>())) return o->id;
    return v;
  }
  if (v.is_array()) {
    json out = json::array();
    for (const auto& e : v) out.push_back(to_released(ctx, e));
    return out;
  }
  if (v.is_object()) {
    json out = json::object();
    for (auto it = v.begin(); it != v.end(); ++it)
      if (it.key() != "token") out[it.key()] = to_released(ctx, it.value());
    return out;
  }
  return v;
}

std::string value_text(const json& v) {
  if (v.is_null()) return "";
  if (v.is_string()) return v.get<std::string>();
  return v.dump();
}

std::string field_text(const json& content, const char* key) {
  if (!content.is_object()) return "";
  auto it = content.find(key);
  return it == content.end() ? "" : value_text(*it);
}

// Ids in order of first appearance, each once.
struct IdList {
  std::vector<std::string> ids;
  std::set<std::string> seen;
  void add(const std::string& id) {
    if (!id.empty() && seen.insert(id).second) ids.push_back(id);
  }
  void add_mentioned(const std::string& text) {
    for (const auto& id : checks::mentioned_ids(text)) add(id);
  }
  // Strings inside a rule answer that are catalog tokens or released ids.
  void add_from(const FrameContext& ctx, const json& v) {
    if (v.is_string()) {
      const std::string s = v.get<std::string>();
      if (const auto* o = ctx.by_token(s)) add(o->id);
      else if (ctx.by_id(s)) add(s);
    } else if (v.is_array() || v.is_object()) {
      for (const auto& e : v) add_from(ctx, e);
    }
  }
};

// The annotated views carry their tokens already; boxes are drawn on the raw images only.
bool shows_views(const FrameSheetInputs& in, bool raw) { return !raw && !in.ego_view.empty(); }

void add_boxes(SheetData& d, const FrameSheetInputs& in, const std::vector<std::string>& ids, bool raw) {
  if (shows_views(in, raw)) return;
  for (const std::string& id : ids) {
    const auto* o = in.context->by_id(id);
    if (!o || !o->record) continue;
    const auto source = box_source(o->record->source);
    if (!source) continue;
    const ObjectRecord& r = *o->record;
    // The source view decides the panels, so an ego_only object never gets a roadside box from
    // a stray token (and the reverse).
    if (*source != BoxSource::InfraOnly && !r.ego_label_token.empty()) {
      auto it = in.ego_boxes.find(r.ego_label_token);
      if (it != in.ego_boxes.end()) d.ego.boxes.push_back({it->second, {}, id, *source});
    }
    if (*source != BoxSource::EgoOnly && !r.infra_label_token.empty()) {
      auto it = in.roadside_boxes.find(r.infra_label_token);
      if (it != in.roadside_boxes.end()) d.roadside.boxes.push_back({it->second, {}, id, *source});
    }
  }
}

void fill_frame_parts(SheetData& d, const FrameSheetInputs& in, bool raw) {
  const bool views = shows_views(in, raw);
  d.ego.bgr = views ? in.ego_view : in.ego;
  d.ego.key = views ? in.ego_key + "#annotated" : in.ego_key;
  d.roadside.bgr = views && !in.roadside_view.empty() ? in.roadside_view : in.roadside;
  d.roadside.key = views && !in.roadside_view.empty() ? in.roadside_key + "#annotated" : in.roadside_key;
  d.ego.problem = in.ego_problem;
  d.roadside.problem = in.roadside_problem;
  for (const auto& o : in.context->catalog) {
    const auto source = box_source(o.record->source);
    d.objects.push_back({o.id, o.record->category, o.record->distance_m, o.record->position_bin,
                         source.value_or(BoxSource::Both), std::string(motion_state_name(o.record->motion)), false,
                         o.token});
  }
}

// The objects the item refers to, highlighted and listed first in the catalog; an L2
// description refers to every object, which would highlight nothing, so none are marked.
void mark_queried(SheetData& d, const std::vector<std::string>& ids) {
  if (ids.size() >= d.objects.size()) return;
  const std::set<std::string> wanted(ids.begin(), ids.end());
  for (auto& o : d.objects) o.queried = wanted.count(o.id) > 0;
}

std::string joined(const std::vector<std::string>& parts, const char* sep) {
  std::string s;
  for (size_t i = 0; i < parts.size(); ++i) s += (i ? sep : "") + parts[i];
  return s;
}

std::string id_list_text(const std::vector<std::string>& ids) {
  if (ids.empty()) return "none";
  std::string s;
  for (size_t i = 0; i < ids.size(); ++i) s += (i ? ", [" : "[") + ids[i] + "]";
  return s;
}

json parse_content(const std::string& text) {
  try {
    return json::parse(text);
  } catch (const json::exception&) {
    return json{{"unparsed_content", text}};
  }
}

const CdqaItem* cdqa_item(const FrameContext& ctx, const std::string& template_id) {
  for (const auto& c : ctx.cdqa)
    if (c.template_id == template_id) return &c;
  return nullptr;
}

std::string eligibility_text(const CdqaItem& item) {
  if (item.eligible) return "eligible";
  return item.exclusion_reason.empty() ? "not eligible" : "not eligible: " + item.exclusion_reason;
}

// The L3 record's objects: its template slots, the ids its text mentions, the rule answer's.
std::vector<std::string> l3_objects(const FrameContext& ctx, const CdqaItem* item, const json& content) {
  IdList ids;
  if (item)
    for (const auto& t : item->slot_tokens)
      if (const auto* o = t.empty() ? nullptr : ctx.by_token(t)) ids.add(o->id);
  for (const char* k : {"question", "answer", "reason", "drafted_answer"}) ids.add_mentioned(field_text(content, k));
  if (item) ids.add_from(ctx, item->rule_answer);
  return ids.ids;
}

// As the released answer reads: "Closer", "[I1]: distance 78.7 m", "[I1], [I3]", "[]".
std::string answer_display(const json& a) {
  if (a.is_string()) return a.get<std::string>();
  if (a.is_object() && a.contains("id")) {
    const std::string id = value_text(a["id"]);
    std::string s = id.empty() ? "N/A" : "[" + id + "]";
    if (a.contains("factor")) s += ": " + value_text(a["factor"]);
    return s;
  }
  if (a.is_array() && std::all_of(a.begin(), a.end(), [](const json& e) { return e.is_string(); })) {
    if (a.empty()) return "[]";
    std::vector<std::string> ids;
    for (const auto& e : a) ids.push_back("[" + e.get<std::string>() + "]");
    return joined(ids, ", ");
  }
  return value_text(a);
}

std::string rule_answer_text(const FrameContext& ctx, const CdqaItem* item, const json& content) {
  const json a = item && !item->rule_answer.is_null() ? item->rule_answer
                 : content.is_object() && content.contains("rule_answer") ? content["rule_answer"]
                                                                          : json();
  return a.is_null() ? "" : answer_display(to_released(ctx, a));
}

std::string version_text(const db::ItemVersion& v) {
  std::string s = "version " + std::to_string(v.version_no) + ", " + v.origin;
  if (v.origin == "corrected") return s + (v.author.empty() ? "" : " by " + v.author);
  if (!v.drafter.empty()) s += ", drafter " + v.drafter;
  if (!v.server_model.empty() || !v.model.empty()) s += " (" + (v.server_model.empty() ? v.model : v.server_model) + ")";
  return s;
}

void add_checks(SheetData& d, const db::ItemVersion& v, const std::string& prefix = "") {
  for (const auto& c : v.checks) d.checks.push_back({prefix + c.check, c.passed, joined(c.messages, "; ")});
}

std::string safe_file_name(const std::string& id) {
  std::string s = id;
  for (char& ch : s) {
    const bool ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
                    ch == '.' || ch == '_' || ch == '-';
    if (!ok) ch = '_';
  }
  return s;
}

// Sheets encoded on worker threads and each renamed into place once complete. SheetPngWriter
// writes straight to the final name, which a killed run would leave truncated.
class AtomicPngWriter {
 public:
  explicit AtomicPngWriter(int threads, size_t max_queued = 4) : max_queued_(std::max<size_t>(max_queued, 1)) {
    for (int i = 0; i < std::max(threads, 1); ++i) threads_.emplace_back([this] { work(); });
  }
  ~AtomicPngWriter() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    changed_.notify_all();
    for (auto& t : threads_) t.join();
  }
  AtomicPngWriter(const AtomicPngWriter&) = delete;
  AtomicPngWriter& operator=(const AtomicPngWriter&) = delete;

  void write(cv::Mat sheet, fs::path path) {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return queue_.size() < max_queued_ || !error_.empty(); });
    if (!error_.empty()) throw std::runtime_error(error_);
    queue_.emplace_back(std::move(sheet), std::move(path));
    lock.unlock();
    changed_.notify_all();
  }

  void finish() {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return queue_.empty() && busy_ == 0; });
    if (!error_.empty()) throw std::runtime_error(error_);
  }

  int64_t written() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return written_;
  }

 private:
  static std::string write_one(const cv::Mat& sheet, const fs::path& path) {
    std::vector<uchar> bytes;
    try {
      if (!cv::imencode(".png", sheet, bytes)) return "cannot encode sheet " + path.string();
    } catch (const cv::Exception& e) {
      return "cannot encode sheet " + path.string() + ": " + e.what();
    }
    const fs::path part = path.string() + ".part";
    {
      std::ofstream out(part, std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      out.close();
      if (!out) return "cannot write " + part.string();
    }
    std::error_code ec;
    fs::rename(part, path, ec);
    if (ec) return "cannot rename " + part.string() + " to " + path.string() + ": " + ec.message();
    return "";
  }

  void work() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      changed_.wait(lock, [&] { return !queue_.empty() || stopping_; });
      if (queue_.empty()) return;
      auto [sheet, path] = std::move(queue_.front());
      queue_.pop_front();
      ++busy_;
      lock.unlock();
      changed_.notify_all();
      std::string error = write_one(sheet, path);
      sheet.release();  // before the lock: the renderer reuses the buffer once nobody holds it
      lock.lock();
      --busy_;
      if (error.empty()) ++written_;
      else if (error_.empty()) error_ = std::move(error);
      changed_.notify_all();
    }
  }

  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::pair<cv::Mat, fs::path>> queue_;
  size_t max_queued_;
  size_t busy_ = 0;
  int64_t written_ = 0;
  std::string error_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace

FrameSheetCache::FrameSheetCache(size_t capacity) : capacity_(std::max<size_t>(capacity, 1)) {}

void FrameSheetCache::clear() {
  entries_.clear();
  frames_.clear();
  frames_db_.clear();
}

const Rules* FrameSheetCache::rules(db::WorkDb* db) {
  if (db && rules_db_ != db->conn().path()) {
    rules_.reset();
    rules_db_ = db->conn().path();
  }
  if (!rules_) {
    try {
      const std::string version = db ? db->meta("rules_version").value_or("") : std::string();
      const fs::path built_with = templates_dir() / (version + ".json");
      rules_.emplace(load_rules(!version.empty() && fs::exists(built_with) ? built_with : default_rules_path()));
    } catch (const std::exception&) {
      rules_.emplace(std::nullopt);
    }
  }
  return *rules_ ? &**rules_ : nullptr;
}

const FrameSheetInputs& FrameSheetCache::frame(db::WorkDb& db, const fs::path& spd_root, const std::string& sample_id) {
  if (frames_db_ != db.conn().path()) {
    entries_.clear();
    frames_.clear();
    for (auto& f : db.frames()) frames_[f.sample_id] = f;
    frames_db_ = db.conn().path();
  }
  for (auto it = entries_.begin(); it != entries_.end(); ++it) {
    if (it->first != sample_id) continue;
    entries_.splice(entries_.begin(), entries_, it);
    return *entries_.front().second;
  }
  auto f = frames_.find(sample_id);
  if (f == frames_.end()) throw db::ReviewError("unknown frame '" + sample_id + "'");
  const FrameRecord& fr = f->second;
  auto in = std::make_unique<FrameSheetInputs>();
  in->context = load_frame_context(db, fr);
  const fs::path ego = spd_root / fr.ego_image;
  in->ego = decode_image(ego, in->ego_problem, images_decoded_);
  in->ego_key = ego.string();
  in->ego_boxes = read_label_boxes(spd_root / "vehicle-side" / "label" / "lidar" / (fr.vehicle_frame + ".json"),
                                   in->problems);
  if (fr.roadside_present && !fr.infra_image.empty()) {
    const fs::path road = spd_root / fr.infra_image;
    in->roadside = decode_image(road, in->roadside_problem, images_decoded_);
    in->roadside_key = road.string();
    in->roadside_boxes = read_label_boxes(
        spd_root / "infrastructure-side" / "label" / "virtuallidar" / (fr.infra_frame + ".json"), in->problems);
  } else {
    in->problems.push_back("the pair has no roadside frame");
  }
  for (const std::string* p : {&in->ego_problem, &in->roadside_problem}) {
    if (p->empty()) continue;
    in->problems.push_back(*p);
    if (!bad_seen_.insert(*p).second) continue;
    bad_images_.push_back(*p);
    if (log_) std::fprintf(log_, "image %s\n", p->c_str());
  }
  add_annotated_views(*in, spd_root, fr, rules(&db));
  ++frames_loaded_;
  entries_.emplace_front(sample_id, std::move(in));
  while (entries_.size() > capacity_) entries_.pop_back();
  return *entries_.front().second;
}

SheetData sheet_for_item(FrameSheetCache& cache, db::WorkDb& db, const fs::path& spd_root, const std::string& item_id,
                         const std::string& footer) {
  const auto st = db::item_status(db.conn(), item_id);
  if (!st) throw db::ReviewError("unknown item '" + item_id + "'");
  return sheet_for_item(cache, db, spd_root, *st, footer);
}

SheetData sheet_for_item(FrameSheetCache& cache, db::WorkDb& db, const fs::path& spd_root, const db::ItemStatus& st,
                         const std::string& footer, int version_no) {
  SheetData d;
  d.item_id = st.item_id;
  d.status = st.status;
  d.footer = footer;
  const FrameSheetInputs& in = cache.frame(db, spd_root, st.sample_id);
  const FrameContext& ctx = *in.context;
  fill_frame_parts(d, in, cache.raw_images());

  const auto v = version_no > 0 ? db::item_version(db.conn(), st.item_id, version_no)
                                 : db::current_version(db.conn(), st.item_id);
  d.layer = st.layer + (v ? ", version " + std::to_string(v->version_no) : ", no version");
  const json content = v ? parse_content(v->content_json) : json::object();

  std::vector<std::string> ids;
  if (!v) d.text.push_back({"No draft yet", "This item has no drafted version to review."});
  if (content.contains("unparsed_content"))
    d.text.push_back({"Unparsed answer", field_text(content, "unparsed_content")});

  if (st.layer == "L2") {
    d.text.push_back({"Ego view", field_text(content, "ego_view")});
    d.text.push_back({"Roadside view", field_text(content, "roadside_view")});
    d.text.push_back({"Complementary observations", field_text(content, "complementary_observations")});
    // The description covers the whole scene, so every catalog object is relevant.
    for (const auto& o : ctx.catalog) ids.push_back(o.id);
    size_t both = 0, ego = 0, road = 0;
    for (const auto& o : ctx.catalog) {
      both += o.record->source == SourceView::Both;
      ego += o.record->source == SourceView::EgoOnly;
      road += o.record->source == SourceView::InfraOnly;
    }
    d.fields.push_back({"catalog", std::to_string(ctx.catalog.size()) + " objects: " + std::to_string(both) +
                                       " both, " + std::to_string(ego) + " ego only, " + std::to_string(road) +
                                       " roadside only"});
  } else if (st.layer == "L3") {
    const CdqaItem* item = cdqa_item(ctx, st.template_id);
    const std::string question = field_text(content, "question");
    d.text.push_back({"Question", question.empty() && item ? item->question_released : question});
    d.text.push_back({"Answer", field_text(content, "answer")});
    d.text.push_back({"Reason", field_text(content, "reason")});
    const std::string drafted = field_text(content, "drafted_answer");
    if (!drafted.empty() && drafted != field_text(content, "answer"))
      d.text.push_back({"Drafted answer (replaced by the rule answer)", drafted});
    ids = l3_objects(ctx, item, content);
    d.fields.push_back({"template", st.template_id});
    std::string source = field_text(content, "answer_source");
    if (source.empty() && item) source = item->answer_source;
    d.fields.push_back({"answer_source", source});
    const std::string rule = rule_answer_text(ctx, item, content);
    if (!rule.empty()) d.fields.push_back({"rule_answer", rule});
    if (item) {
      d.fields.push_back({"use", item->use});
      d.fields.push_back({"eligibility", eligibility_text(*item)});
    }
    d.fields.push_back({"objects", id_list_text(ids)});
  } else if (st.layer == "L4") {
    static const char* kParts[] = {"scene_overview", "critical_objects_v2x", "decision_reasoning"};
    static const char* kDefaultHeadings[] = {"Part 1 - Scene overview", "Part 2 - V2X-aware critical objects",
                                             "Part 3 - Decision reasoning"};
    const Rules* rules = cache.rules(&db);
    IdList l4;
    for (size_t i = 0; i < 3; ++i) {
      std::string heading = kDefaultHeadings[i];
      if (rules && i < rules->l4.part_headings.size()) heading = rules->l4.part_headings[i];
      const std::string body = field_text(content, kParts[i]);
      d.text.push_back({heading, body});
      l4.add_mentioned(body);
    }
    const std::string role = field_text(content, "trajectory_grounded_infra_role");
    if (!role.empty()) d.text.push_back({"Roadside role", role});
    std::vector<std::string> critical;
    if (rules)
      for (const auto* o : critical_objects(ctx, rules->l4)) critical.push_back(o->id);
    for (const auto& id : critical) l4.add(id);
    ids = l4.ids;
    d.fields.push_back({"critical objects", rules ? id_list_text(critical) : "rules file unreadable"});
    if (ctx.plan) {
      d.fields.push_back({"command", std::string(command_name(ctx.plan->command))});
      d.fields.push_back({"maneuver", std::string(1, ctx.plan->maneuver)});
    }
  }
  if (v) {
    d.fields.push_back({"version", version_text(*v)});
    if (!v->note.empty()) d.fields.push_back({"version note", v->note});
    d.fields.push_back({"draft status", v->draft_status});
    add_checks(d, *v);
  }
  for (const auto& p : in.problems) d.fields.push_back({"missing input", p});
  // Blind: the audit (version_no 1) sees no other reviewer's verdict.
  if (version_no == 0) d.history = item_history(db.conn(), st.item_id);
  mark_queried(d, ids);
  add_boxes(d, in, ids, cache.raw_images());
  return d;
}

SheetData sheet_for_frame(FrameSheetCache& cache, db::WorkDb& db, const fs::path& spd_root,
                          const std::string& sample_id, std::vector<db::ItemStatus> statuses,
                          const std::string& footer) {
  if (statuses.empty()) {
    db::StatusFilter f;
    f.sample_id = sample_id;
    f.layer = "L3";
    statuses = db::item_statuses(db.conn(), f);
  }
  SheetData d;
  d.item_id = sample_id;
  d.footer = footer;
  const FrameSheetInputs& in = cache.frame(db, spd_root, sample_id);
  const FrameContext& ctx = *in.context;
  fill_frame_parts(d, in, cache.raw_images());

  IdList ids;
  std::map<std::string, int> by_status;
  int records = 0, clean = 0;
  for (const auto& st : statuses) {
    if (st.layer != "L3" || st.sample_id != sample_id) continue;
    ++records;
    ++by_status[st.status];
    const auto v = db::current_version(db.conn(), st.item_id);
    const json content = v ? parse_content(v->content_json) : json::object();
    const CdqaItem* item = cdqa_item(ctx, st.template_id);
    std::string question = field_text(content, "question");
    if (question.empty() && item) question = item->question_released;
    std::string heading = std::to_string(records) + ". " + st.template_id + "  [" + st.status;
    if (v) heading += ", v" + std::to_string(v->version_no);
    heading += "]";
    std::string body = "Q: " + question;
    if (v) {
      body += "\nA: " + field_text(content, "answer");
      body += "\nReason: " + field_text(content, "reason");
    }
    d.text.push_back({heading, body});
    for (const auto& id : l3_objects(ctx, item, content)) ids.add(id);
    const std::string rule = rule_answer_text(ctx, item, content);
    if (!rule.empty()) d.fields.push_back({st.template_id, rule + (item && !item->eligible ? " (not eligible)" : "")});
    bool all_passed = v.has_value();
    if (v)
      for (const auto& c : v->checks)
        if (!c.passed) {
          all_passed = false;
          d.checks.push_back({st.template_id + ": " + c.check, false, joined(c.messages, "; ")});
        }
    clean += all_passed;
  }
  d.checks.insert(d.checks.begin(),
                  SheetCheck{std::to_string(clean) + " of " + std::to_string(records) + " records pass every check",
                             clean == records, ""});
  std::vector<std::string> counts;
  for (const auto& [s, n] : by_status) counts.push_back(std::to_string(n) + " " + s);
  d.layer = "L3, " + std::to_string(records) + " QA records";
  d.status = joined(counts, ", ");
  for (const auto& p : in.problems) d.fields.push_back({"missing input", p});
  mark_queried(d, ids.ids);
  add_boxes(d, in, ids.ids, cache.raw_images());
  return d;
}

fs::path recorded_spd_root(db::WorkDb& db) {
  const auto root = db.meta("spd_root");
  if (!root || root->empty())
    throw std::runtime_error(db.conn().path() + " records no spd_root (run covlm build, or pass --spd)");
  return *root;
}

SheetsReport render_review_sheets(const SheetsOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  if (!fs::is_regular_file(o.work_db, ec)) throw std::runtime_error("no work database at " + o.work_db.string());
  if (o.out.empty()) throw std::runtime_error("no output folder given");
  if (const std::string p = sheet_size_problem(o.width, o.height); !p.empty()) throw std::invalid_argument(p);
  // Only reads: opened read-only, so a read-only database (or folder) can be rendered.
  db::WorkDb db(o.work_db, db::Connection::ReadOnly{});
  const fs::path root = o.spd_root.empty() ? recorded_spd_root(db) : o.spd_root;
  fs::create_directories(o.out);

  std::vector<db::ItemStatus> statuses;
  for (auto& st : db::item_statuses(db.conn(), o.filter))
    if (st.version_no > 0) statuses.push_back(std::move(st));

  // llvmpipe's rasteriser threads (one per core by default) and the PNG encoders fight over the
  // same cores; rasterising in the rendering thread is a little faster on an idle 2-core machine
  // and nearly twice as fast on a busy one (bench_sheets: 47 -> 50 and 17 -> 29 sheets/s). Read
  // when the EGL display is initialised; a value the user set is kept.
  ::setenv("LP_NUM_THREADS", "0", 0);
  OffscreenOptions ro;
  ro.width = o.width;
  ro.height = o.per_frame && o.frame_sheet_height > 0 ? o.frame_sheet_height : o.height;
  OffscreenRenderer renderer(ro);
  AtomicPngWriter writer(o.png_threads);
  FrameSheetCache cache(2);
  cache.show_raw_images(o.raw_images);
  cache.set_log(o.log);
  SheetsReport rep;
  std::set<std::string> frames;

  auto progress = [&](int64_t done, int64_t total) {
    if (o.log && (done % 100 == 0 || done == total))
      std::fprintf(o.log, "sheets: %lld / %lld\n", static_cast<long long>(done), static_cast<long long>(total));
  };

  if (o.per_frame) {
    // Frames with a selected QA record, in item order; each sheet shows all the frame's records.
    std::vector<std::string> samples;
    std::set<std::string> listed;
    for (const auto& st : statuses)
      if (st.layer == "L3" && listed.insert(st.sample_id).second) samples.push_back(st.sample_id);
    int64_t k = 0;
    for (const auto& s : samples) {
      frames.insert(s);
      ++k;
      const std::string footer = "frame " + std::to_string(k) + " / " + std::to_string(samples.size()) +
                                 " | covlm review sheets | " + o.work_db.filename().string();
      SheetData d = sheet_for_frame(cache, db, root, s, {}, footer);
      writer.write(renderer.render(d), o.out / (safe_file_name(s) + ".png"));
      progress(k, static_cast<int64_t>(samples.size()));
    }
  } else {
    const int64_t total = static_cast<int64_t>(statuses.size());
    for (int64_t k = 0; k < total; ++k) {
      const db::ItemStatus& st = statuses[static_cast<size_t>(k)];
      frames.insert(st.sample_id);
      const std::string footer = "item " + std::to_string(k + 1) + " / " + std::to_string(total) +
                                 " | covlm review sheets | " + o.work_db.filename().string();
      SheetData d = sheet_for_item(cache, db, root, st, footer);
      writer.write(renderer.render(d), o.out / (safe_file_name(st.item_id) + ".png"));
      progress(k + 1, total);
    }
  }
  writer.finish();
  rep.sheets = writer.written();
  rep.frames = static_cast<int64_t>(frames.size());
  rep.images_decoded = static_cast<int64_t>(cache.images_decoded());
  rep.bad_images = cache.bad_images();
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (o.log)
    std::fprintf(o.log, "sheets: %lld written to %s (%lld frames, %lld images decoded, %zu missing or unreadable) in %.1f s\n",
                 static_cast<long long>(rep.sheets), o.out.string().c_str(), static_cast<long long>(rep.frames),
                 static_cast<long long>(rep.images_decoded), rep.bad_images.size(), rep.seconds);
  return rep;
}

}  // namespace covlm::review
