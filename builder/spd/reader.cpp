#include "builder/spd/reader.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <map>
#include <stdexcept>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <exception>
#include <memory>
#include <mutex>
#include <system_error>
#include <thread>
#include <unordered_set>

#include "builder/spd/json_access.h"
#include "builder/spd/label_fixes.h"
#include "builder/spd/validate.h"

namespace covlm::spd {
namespace {
namespace fs = std::filesystem;
namespace dom = simdjson::dom;
using json::FileChecker;
using json::Path;

constexpr std::string_view kVehicleSide = "vehicle-side";
constexpr std::string_view kInfraSide = "infrastructure-side";
constexpr std::string_view kCoopSide = "cooperative";

std::string join(std::string_view a, std::string_view b) {
  std::string out;
  out.reserve(a.size() + 1 + b.size());
  out.append(a);
  out += '/';
  out.append(b);
  return out;
}

std::string in_quotes(std::string_view s) { return "\"" + std::string(s) + "\""; }

std::string format_double(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 3);
  return std::string(buf, r.ptr);
}

// Why a path from data_info.json must not be followed, or "" when it is safe. The tree is input
// only: a path must stay inside its side folder, so "../../etc/passwd" or "/etc/passwd" is
// reported and never opened.
std::string unsafe_path_reason(std::string_view p) {
  if (p.empty()) return "expected a relative path, found an empty string";
  if (p.find('\0') != std::string_view::npos) return "path contains a NUL character";
  // A newline or an escape sequence in a path can only forge terminal output; no file has one.
  for (const char ch : p)
    if (static_cast<unsigned char>(ch) < 0x20 || ch == 0x7f)
      return "path " + in_quotes(escape_control(p)) + " contains a control character";
  if (p.front() == '/')
    return "absolute path " + in_quotes(p) + "; paths are relative to the side folder";
  int depth = 0;
  size_t pos = 0;
  while (pos <= p.size()) {
    size_t end = p.find('/', pos);
    if (end == std::string_view::npos) end = p.size();
    const std::string_view part = p.substr(pos, end - pos);
    if (part == "..") {
      if (--depth < 0) return "path " + in_quotes(p) + " leaves the side folder";
    } else if (!part.empty() && part != ".") {
      ++depth;
    }
    pos = end + 1;
  }
  return {};
}

// Opens files below the root through cached directory descriptors (openat), so the kernel walks
// one path component per file instead of the whole absolute path, and answers "does this image
// exist" from one listing per folder instead of one stat per frame. One per worker thread.
class DirectoryCache {
 public:
  explicit DirectoryCache(std::string root) : root_(std::move(root)) {}
  DirectoryCache(const DirectoryCache&) = delete;
  DirectoryCache& operator=(const DirectoryCache&) = delete;
  ~DirectoryCache() {
    for (const auto& d : dirs_)
      if (d->fd >= 0) ::close(d->fd);
  }

  // open(2) of root/rel; -1 with errno set on failure. O_NONBLOCK: a FIFO in the tree must not
  // hang the reader (it is then reported as not a regular file).
  int open_file(std::string_view rel) {
    std::string_view name;
    Dir* d = locate(rel, name);
    if (d->fd < 0) {
      errno = d->error;
      return -1;
    }
    return ::openat(d->fd, std::string(name).c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  }

  // Whether root/rel is a regular file (following symlinks), from the folder's listing.
  bool is_regular_file(std::string_view rel) {
    std::string_view name;
    Dir* d = locate(rel, name);
    if (d->fd < 0) return false;
    if (!d->listed) list(*d);
    return d->files.count(std::string(name)) > 0;
  }

 private:
  struct Dir {
    std::string rel;
    int fd = -1;
    int error = 0;  // errno of a failed open, replayed for every file below it
    bool listed = false;
    std::unordered_set<std::string> files;  // regular files (or links to them), once listed
  };

  // rel's folder (opened once) and the file name within it.
  Dir* locate(std::string_view rel, std::string_view& name) {
    const size_t slash = rel.rfind('/');
    const std::string_view dir =
        slash == std::string_view::npos ? std::string_view() : rel.substr(0, slash);
    name = slash == std::string_view::npos ? rel : rel.substr(slash + 1);
    // A tree has a dozen folders: a linear search beats hashing here.
    for (auto& d : dirs_)
      if (d->rel == dir) return d.get();
    auto d = std::make_unique<Dir>();
    d->rel = std::string(dir);
    const std::string abs = dir.empty() ? root_ : join(root_, dir);
    d->fd = ::open(abs.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    d->error = d->fd < 0 ? errno : 0;
    dirs_.push_back(std::move(d));
    return dirs_.back().get();
  }

  static void list(Dir& d) {
    d.listed = true;
    const int fd = ::dup(d.fd);
    if (fd < 0) return;
    DIR* dir = ::fdopendir(fd);
    if (dir == nullptr) {
      ::close(fd);
      return;
    }
    while (const dirent* e = ::readdir(dir)) {
      bool regular = e->d_type == DT_REG;
      if (e->d_type == DT_LNK || e->d_type == DT_UNKNOWN) {  // resolve: a link to an image counts
        struct stat st {};
        regular = ::fstatat(d.fd, e->d_name, &st, 0) == 0 && S_ISREG(st.st_mode);
      }
      if (regular) d.files.emplace(e->d_name);
    }
    ::closedir(dir);
  }

  std::string root_;
  std::vector<std::unique_ptr<Dir>> dirs_;
};

// Reads one JSON file at a time into a reused, padded buffer and parses it with a reused
// simdjson parser. One per worker thread: the parsed document lives in the parser and is valid
// only until the next parse.
class JsonFileParser {
 public:
  explicit JsonFileParser(const std::string& root) : dirs_(root) {}

  // Parses root/fc.file(); on failure records a whole-file problem and returns false.
  bool parse(FileChecker& fc, dom::element& out) {
    const int fd = dirs_.open_file(fc.file());
    if (fd < 0) {
      const int e = errno;
      if (e == ENOENT || e == ENOTDIR)
        fc.problem(std::string(), "missing file");
      else
        fc.problem(std::string(), "cannot open: " + std::generic_category().message(e));
      return false;
    }
    // Fast path: open, one read, close. A regular file's read() returns all it has up to the
    // size asked, so a short read is the end of the file. Should that ever not hold (or the file
    // be something else), the parse fails and the careful path below decides.
    size_t size = 0;
    if (read_fast(fd, size) &&
        parser_.parse(buf_.get(), size, false).get(out) == simdjson::SUCCESS) {
      ::close(fd);
      return true;
    }
    const bool read_ok = read_careful(fd, fc, size);
    ::close(fd);
    if (!read_ok) return false;
    const auto err = parser_.parse(buf_.get(), size, false).get(out);
    if (err == simdjson::SUCCESS) return true;
    // simdjson does not say where; nlohmann's SAX parser does (only run on bad files).
    const json::SyntaxErrorLocation loc = json::locate_syntax_error({buf_.get(), size});
    std::string message = "malformed JSON: " + std::string(simdjson::error_message(err));
    if (!loc.message.empty()) message += " (" + loc.message + ")";
    fc.problem(loc.path, std::move(message));
    return false;
  }

  bool is_regular_file(std::string_view rel) { return dirs_.is_regular_file(rel); }

 private:
  static constexpr size_t kInitialCapacity = 1 << 20;

  // Room for `n` bytes plus simdjson's padding, keeping the first `keep` bytes.
  void reserve(size_t n, size_t keep) {
    if (n + simdjson::SIMDJSON_PADDING <= capacity_) return;
    const size_t cap = std::max({n + simdjson::SIMDJSON_PADDING, 2 * capacity_, kInitialCapacity});
    auto grown = std::make_unique_for_overwrite<char[]>(cap);
    if (keep > 0) std::memcpy(grown.get(), buf_.get(), keep);
    buf_ = std::move(grown);
    capacity_ = cap;
  }

  bool read_fast(int fd, size_t& size) {
    reserve(kInitialCapacity - simdjson::SIMDJSON_PADDING, 0);
    size_t got = 0;
    for (;;) {
      const size_t room = capacity_ - simdjson::SIMDJSON_PADDING - got;
      const ssize_t r = ::read(fd, buf_.get() + got, room);
      if (r < 0) return false;
      got += static_cast<size_t>(r);
      if (r == 0 || static_cast<size_t>(r) < room) break;
      reserve(2 * capacity_, got);  // filled the buffer: there may be more
    }
    size = got;
    return true;
  }

  bool read_careful(int fd, FileChecker& fc, size_t& size) {
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
      fc.problem(std::string(), "not a regular file");
      return false;
    }
    if (::lseek(fd, 0, SEEK_SET) != 0) {
      fc.problem(std::string(), "cannot read: " + std::generic_category().message(errno));
      return false;
    }
    reserve(static_cast<size_t>(st.st_size), 0);
    size_t got = 0;
    for (;;) {
      if (got + simdjson::SIMDJSON_PADDING == capacity_) reserve(2 * capacity_, got);
      const ssize_t r = ::read(fd, buf_.get() + got, capacity_ - simdjson::SIMDJSON_PADDING - got);
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) {
        fc.problem(std::string(), "cannot read: " + std::generic_category().message(errno));
        return false;
      }
      if (r == 0) break;
      got += static_cast<size_t>(r);
    }
    size = got;
    return true;
  }

  DirectoryCache dirs_;
  dom::parser parser_;
  std::unique_ptr<char[]> buf_;
  size_t capacity_ = 0;
};

// ---------------------------------------------------------------------------------------------
// data_info.json records

void add_note(std::vector<ReaderNote>& notes, std::string_view what, const std::string& where) {
  for (auto& n : notes)
    if (n.what == what) {
      ++n.count;
      return;
    }
  notes.push_back({std::string(what), 1, where});
}

// What a string field holds, and so how it is checked beyond being a string.
enum class StringKind : uint8_t {
  Path,        // names a file under the side folder: must not escape it
  FrameId,     // becomes part of file names and keys: 6 digits
  SequenceId,  // 4 digits
  Text,        // not used in a path or a key
};

template <class Frame>
struct StringField {
  std::string_view key;
  std::string Frame::*member;
  StringKind kind;
  bool required;
};

// Records a problem when `s` (read from `key` of the object at `p`) does not have the shape of
// `kind`; true when it does.
bool check_string_kind(FileChecker& fc, const Path& p, std::string_view key, const std::string& s,
                       StringKind kind) {
  std::string why;
  switch (kind) {
    case StringKind::Path: why = unsafe_path_reason(s); break;
    case StringKind::FrameId: why = frame_id_problem(s); break;
    case StringKind::SequenceId: why = sequence_id_problem(s); break;
    case StringKind::Text: break;
  }
  if (why.empty()) return true;
  fc.problem(p.key(key), why);
  return false;
}

constexpr StringField<VehicleFrame> kVehicleStrings[] = {
    {"image_path", &VehicleFrame::image_path, StringKind::Path, true},
    {"pointcloud_path", &VehicleFrame::pointcloud_path, StringKind::Path, true},
    {"calib_camera_intrinsic_path", &VehicleFrame::calib_camera_intrinsic_path, StringKind::Path, true},
    {"calib_lidar_to_camera_path", &VehicleFrame::calib_lidar_to_camera_path, StringKind::Path, true},
    {"calib_lidar_to_novatel_path", &VehicleFrame::calib_lidar_to_novatel_path, StringKind::Path, true},
    {"calib_novatel_to_world_path", &VehicleFrame::calib_novatel_to_world_path, StringKind::Path, true},
    {"label_camera_std_path", &VehicleFrame::label_camera_std_path, StringKind::Path, true},
    {"label_lidar_std_path", &VehicleFrame::label_lidar_std_path, StringKind::Path, true},
    {"intersection_loc", &VehicleFrame::intersection_loc, StringKind::Text, true},
    {"frame_id", &VehicleFrame::frame_id, StringKind::FrameId, true},
    {"start_frame_id", &VehicleFrame::start_frame_id, StringKind::FrameId, true},
    {"end_frame_id", &VehicleFrame::end_frame_id, StringKind::FrameId, true},
    {"sequence_id", &VehicleFrame::sequence_id, StringKind::SequenceId, true},
};

// camera_ip/camera_id/lidar_id are known only from DAIR-V2X-C (format spec §2.2): optional.
constexpr StringField<InfraFrame> kInfraStrings[] = {
    {"image_path", &InfraFrame::image_path, StringKind::Path, true},
    {"pointcloud_path", &InfraFrame::pointcloud_path, StringKind::Path, true},
    {"calib_camera_intrinsic_path", &InfraFrame::calib_camera_intrinsic_path, StringKind::Path, true},
    {"calib_virtuallidar_to_camera_path", &InfraFrame::calib_virtuallidar_to_camera_path, StringKind::Path,
     true},
    {"calib_virtuallidar_to_world_path", &InfraFrame::calib_virtuallidar_to_world_path, StringKind::Path, true},
    {"label_camera_std_path", &InfraFrame::label_camera_std_path, StringKind::Path, true},
    {"label_lidar_std_path", &InfraFrame::label_lidar_std_path, StringKind::Path, true},
    {"intersection_loc", &InfraFrame::intersection_loc, StringKind::Text, true},
    {"camera_ip", &InfraFrame::camera_ip, StringKind::Text, false},
    {"camera_id", &InfraFrame::camera_id, StringKind::Text, false},
    {"lidar_id", &InfraFrame::lidar_id, StringKind::Text, false},
    {"frame_id", &InfraFrame::frame_id, StringKind::FrameId, true},
    {"sequence_id", &InfraFrame::sequence_id, StringKind::SequenceId, true},
};

template <class Frame, size_t N>
void read_strings(FileChecker& fc, dom::object o, const Path& p,
                  const StringField<Frame> (&fields)[N], Frame& f) {
  for (const auto& sf : fields) {
    std::string& s = f.*sf.member;
    if (fc.get_string(o, p, sf.key, s, sf.required)) check_string_kind(fc, p, sf.key, s, sf.kind);
  }
}

void read_vehicle_record(FileChecker& fc, dom::object o, const Path& p, VehicleFrame& f) {
  read_strings(fc, o, p, kVehicleStrings, f);
  fc.get_timestamp(o, p, "image_timestamp", f.image_timestamp);
  fc.get_timestamp(o, p, "pointcloud_timestamp", f.pointcloud_timestamp);
  dom::element e;
  if (fc.member(o, p, "num_frames", e)) fc.as_count(e, p.key("num_frames"), f.num_frames);
}

// A range of frame ids inside the sequence (start_frame_id ... end_frame_id); both read.
void read_frame_range(FileChecker& fc, dom::object o, const Path& p, FrameRange& r) {
  if (fc.get_string(o, p, "start_frame_id", r.start_frame_id))
    check_string_kind(fc, p, "start_frame_id", r.start_frame_id, StringKind::FrameId);
  if (fc.get_string(o, p, "end_frame_id", r.end_frame_id))
    check_string_kind(fc, p, "end_frame_id", r.end_frame_id, StringKind::FrameId);
}

void read_infra_record(FileChecker& fc, dom::object o, const Path& p, InfraFrame& f) {
  read_strings(fc, o, p, kInfraStrings, f);
  fc.get_timestamp(o, p, "image_timestamp", f.image_timestamp);
  fc.get_timestamp(o, p, "pointcloud_timestamp", f.pointcloud_timestamp);
  dom::element e;
  // The type of the infrastructure num_frames is unconfirmed (format spec §2.2); optional.
  if (fc.member(o, p, "num_frames", e, false)) fc.as_count(e, p.key("num_frames"), f.num_frames);
  const Path sp = p.key("valid_frames_splits");
  dom::array splits;
  if (fc.member(o, p, "valid_frames_splits", e) && fc.as_array(e, sp, splits)) {
    size_t i = 0;
    for (dom::element s : splits) {
      const Path ip = sp.index(i++);
      dom::object so;
      if (!fc.as_object(s, ip, so)) continue;
      FrameRange r;
      read_frame_range(fc, so, ip, r);
      f.valid_frames_splits.push_back(std::move(r));
    }
  }
}

constexpr std::string_view kEmptyOffsetNote = "system_error_offset \"\" (the DAIR-V2X-C form) read as zero";

void read_coop_record(FileChecker& fc, dom::object o, const Path& p, CoopPair& c, std::vector<ReaderNote>& notes) {
  const std::pair<std::string_view, std::string*> frames[] = {{"vehicle_frame", &c.vehicle_frame},
                                                              {"infrastructure_frame", &c.infrastructure_frame}};
  for (const auto& [key, out] : frames)
    if (fc.get_string(o, p, key, *out)) check_string_kind(fc, p, key, *out, StringKind::FrameId);
  const std::pair<std::string_view, std::string*> seqs[] = {{"vehicle_sequence", &c.vehicle_sequence},
                                                            {"infrastructure_sequence", &c.infrastructure_sequence}};
  for (const auto& [key, out] : seqs)
    if (fc.get_string(o, p, key, *out)) check_string_kind(fc, p, key, *out, StringKind::SequenceId);
  const Path op = p.key("system_error_offset");
  dom::element e;
  if (!fc.member(o, p, "system_error_offset", e)) return;
  std::string_view s;
  if (e.get_string().get(s) == simdjson::SUCCESS && s.empty()) {
    // DAIR-V2X-C wrote "" for "no offset" (format spec §2.3); SPD readers add the numbers
    // directly, so "" is read as a zero offset and is not a problem.
    c.system_error_offset = {};
    add_note(notes, kEmptyOffsetNote, fc.file() + ": field '" + op.str() + "'");
    return;
  }
  dom::object oo;
  if (e.get_object().get(oo) != simdjson::SUCCESS) {
    fc.problem(op, "expected an object {delta_x, delta_y} (or \"\"), found " + json::describe(e));
    return;
  }
  fc.get_number(oo, op, "delta_x", c.system_error_offset.delta_x, ranges::kOffset);
  fc.get_number(oo, op, "delta_y", c.system_error_offset.delta_y, ranges::kOffset);
}

// Parses one data_info.json: a JSON array of flat objects. Records that are not objects are
// reported and skipped (there is no frame to keep); every object becomes a frame, however
// broken, so counts stay meaningful. `json_index[k]` is the array position of records[k].
template <class Record, class ReadFn>
void read_data_info(JsonFileParser& jp, FileChecker& fc, std::vector<Record>& records,
                    std::vector<size_t>& json_index, ReadFn read_record) {
  dom::element root;
  if (!jp.parse(fc, root)) return;
  const Path rp;
  dom::array a;
  if (root.get_array().get(a) != simdjson::SUCCESS) {
    fc.problem(rp, "expected an array of frame records, found " + json::describe(root));
    return;
  }
  records.reserve(a.size());
  size_t i = 0;
  for (dom::element e : a) {
    const Path p = rp.index(i);
    dom::object o;
    const size_t before = fc.problem_count();
    if (fc.as_object(e, p, o)) {
      records.emplace_back();
      read_record(fc, o, p, records.back());
      records.back().has_problems = fc.problem_count() != before;
      json_index.push_back(i);
    }
    ++i;
  }
}

// Indexes frames by id; a repeated id is a problem and only the first is indexed.
// A frame whose id is malformed is not indexed (its id was reported): nothing may find it.
template <class Frame>
void index_frames(FileChecker& fc, std::vector<Frame>& frames, const std::vector<size_t>& json_index,
                  std::unordered_map<std::string, size_t>& index) {
  index.reserve(frames.size());
  const Path rp;
  for (size_t k = 0; k < frames.size(); ++k) {
    const std::string& id = frames[k].frame_id;
    if (!frame_id_problem(id).empty()) continue;
    const auto [it, inserted] = index.emplace(id, k);
    if (!inserted) {
      fc.problem(rp.index(json_index[k]).key("frame_id"),
                 "duplicate frame id " + in_quotes(id) + " (first at [" +
                     std::to_string(json_index[it->second]) + "])");
      frames[k].has_problems = frames[it->second].has_problems = true;
    }
  }
}

// Per sequence, in frame id order (6 digits each, so text order is numeric order), both
// timestamps must strictly increase: speeds divide by their differences, and key-frame
// selection and the planning horizon look frames up by time. The later frame of a bad step is
// reported and marked.
template <class Frame>
void check_timestamps(FileChecker& fc, std::vector<Frame>& frames, const std::vector<size_t>& json_index) {
  const Path rp;
  std::map<std::string, std::vector<size_t>> by_sequence;
  for (size_t k = 0; k < frames.size(); ++k)
    if (frame_id_problem(frames[k].frame_id).empty() && sequence_id_problem(frames[k].sequence_id).empty())
      by_sequence[frames[k].sequence_id].push_back(k);
  for (auto& [seq, ks] : by_sequence) {
    std::sort(ks.begin(), ks.end(), [&](size_t a, size_t b) {
      return frames[a].frame_id != frames[b].frame_id ? frames[a].frame_id < frames[b].frame_id : a < b;
    });
    for (size_t i = 1; i < ks.size(); ++i) {
      const Frame& prev = frames[ks[i - 1]];
      Frame& cur = frames[ks[i]];
      if (prev.frame_id == cur.frame_id) continue;  // a duplicate, reported already
      const std::pair<const char*, int64_t Frame::*> fields[] = {
          {"pointcloud_timestamp", &Frame::pointcloud_timestamp}, {"image_timestamp", &Frame::image_timestamp}};
      for (const auto& [key, member] : fields) {
        if (prev.*member <= 0 || cur.*member <= 0) continue;  // unread: reported already
        if (cur.*member > prev.*member) continue;
        fc.problem(rp.index(json_index[ks[i]]).key(key),
                   std::string(key) + " " + std::to_string(cur.*member) + " of frame " + in_quotes(cur.frame_id) +
                       " is not after " + std::to_string(prev.*member) + " of frame " + in_quotes(prev.frame_id) +
                       " in sequence " + in_quotes(seq) + " (timestamps must strictly increase with the frame id)");
        cur.has_problems = true;
      }
    }
  }
}

int frame_number(const std::string& id) { return std::stoi(id); }  // 6 ASCII digits, checked

// A vehicle record's num_frames must agree with its own start_frame_id and end_frame_id, and
// its frame id must lie between them; a sequence may not list more frames than num_frames.
// (A tree may hold part of a sequence, as the authors' example does, so fewer is fine.)
void check_num_frames(FileChecker& fc, std::vector<VehicleFrame>& frames, const std::vector<size_t>& json_index) {
  const Path rp;
  std::map<std::string, std::pair<size_t, size_t>> listed;  // sequence -> (frames, first record)
  for (size_t k = 0; k < frames.size(); ++k) {
    VehicleFrame& f = frames[k];
    const Path p = rp.index(json_index[k]);
    if (!frame_id_problem(f.frame_id).empty() || !frame_id_problem(f.start_frame_id).empty() ||
        !frame_id_problem(f.end_frame_id).empty() || !sequence_id_problem(f.sequence_id).empty() || f.has_problems)
      continue;  // reported already (a record with a problem, such as an unreadable num_frames, adds no more)
    auto [it, inserted] = listed.emplace(f.sequence_id, std::make_pair(size_t{0}, k));
    ++it->second.first;
    const int start = frame_number(f.start_frame_id), end = frame_number(f.end_frame_id);
    const int id = frame_number(f.frame_id);
    if (f.num_frames != end - start + 1) {
      fc.problem(p.key("num_frames"), "num_frames " + std::to_string(f.num_frames) + " disagrees with start_frame_id " +
                                          in_quotes(f.start_frame_id) + " and end_frame_id " +
                                          in_quotes(f.end_frame_id) + " (" + std::to_string(end - start + 1) +
                                          " frames)");
      f.has_problems = true;
    } else if (id < start || id > end) {
      fc.problem(p.key("frame_id"), "frame " + in_quotes(f.frame_id) + " lies outside its sequence's start_frame_id " +
                                        in_quotes(f.start_frame_id) + " .. end_frame_id " + in_quotes(f.end_frame_id));
      f.has_problems = true;
    }
  }
  for (const auto& [seq, n] : listed) {
    const VehicleFrame& f = frames[n.second];
    if (n.first > static_cast<size_t>(std::max(f.num_frames, 0)))
      fc.problem(rp.index(json_index[n.second]).key("num_frames"),
                 "sequence " + in_quotes(seq) + " lists " + std::to_string(n.first) + " frames, more than its num_frames " +
                     std::to_string(f.num_frames));
  }
}

// Sets `flag` when the checker recorded a problem since `before` (at the end of the scope),
// not counting the `exempt` ones.
struct MarkOnProblem {
  FileChecker& fc;
  size_t before;
  bool& flag;
  size_t exempt = 0;
  ~MarkOnProblem() {
    if (fc.problem_count() - before > exempt) flag = true;
  }
};

void check_coop_pairs(FileChecker& fc, Dataset& ds, const std::vector<size_t>& json_index) {
  const Path rp;
  ds.coop_index.reserve(ds.coop.size());
  for (size_t k = 0; k < ds.coop.size(); ++k) {
    CoopPair& c = ds.coop[k];
    const Path p = rp.index(json_index[k]);
    MarkOnProblem mark{fc, fc.problem_count(), c.has_problems};
    if (frame_id_problem(c.vehicle_frame).empty()) {
      const auto [it, inserted] = ds.coop_index.emplace(c.vehicle_frame, k);
      if (!inserted)
        fc.problem(p.key("vehicle_frame"), "duplicate vehicle_frame " + in_quotes(c.vehicle_frame) +
                                               " (first at [" +
                                               std::to_string(json_index[it->second]) + "])");
      if (std::string why = unsafe_path_reason("label/" + c.vehicle_frame + ".json"); !why.empty())
        fc.problem(p.key("vehicle_frame"), "cannot name a cooperative label file: " + why);
    }
    const bool vehicle_ok = frame_id_problem(c.vehicle_frame).empty();
    const bool infra_ok = frame_id_problem(c.infrastructure_frame).empty();
    const VehicleFrame* vf = vehicle_ok ? ds.find_vehicle(c.vehicle_frame) : nullptr;
    const InfraFrame* inf = infra_ok ? ds.find_infra(c.infrastructure_frame) : nullptr;
    if (vehicle_ok && vf == nullptr)
      fc.problem(p.key("vehicle_frame"), "names vehicle frame " + in_quotes(c.vehicle_frame) +
                                             ", which vehicle-side/data_info.json does not list");
    if (infra_ok && inf == nullptr) {
      fc.problem(p.key("infrastructure_frame"),
                 "names infrastructure frame " + in_quotes(c.infrastructure_frame) +
                     ", which infrastructure-side/data_info.json does not list");
      // The pair itself stays usable: the build treats its roadside view as absent
      // (roadside_present false), which makes nothing up.
      ++mark.exempt;
    }
    if (!c.vehicle_sequence.empty() && !c.infrastructure_sequence.empty() &&
        c.vehicle_sequence != c.infrastructure_sequence)
      fc.problem(p.key("infrastructure_sequence"), "expected the vehicle_sequence " +
                                                       in_quotes(c.vehicle_sequence) + ", found " +
                                                       in_quotes(c.infrastructure_sequence));
    // A frame whose own sequence_id could not be read was reported already; comparing with ""
    // would only add noise.
    if (vf != nullptr && !c.vehicle_sequence.empty() && !vf->sequence_id.empty() &&
        vf->sequence_id != c.vehicle_sequence)
      fc.problem(p.key("vehicle_sequence"),
                 "expected " + in_quotes(vf->sequence_id) + " (the sequence_id of vehicle frame " +
                     in_quotes(c.vehicle_frame) + "), found " + in_quotes(c.vehicle_sequence));
    if (inf != nullptr && !c.infrastructure_sequence.empty() && !inf->sequence_id.empty() &&
        inf->sequence_id != c.infrastructure_sequence)
      fc.problem(p.key("infrastructure_sequence"),
                 "expected " + in_quotes(inf->sequence_id) +
                     " (the sequence_id of infrastructure frame " +
                     in_quotes(c.infrastructure_frame) + "), found " +
                     in_quotes(c.infrastructure_sequence));
  }
}

// ---------------------------------------------------------------------------------------------
// Calibration and labels

// Checks a loaded rotation and stores its projection onto SO(3), so inverses and chains built
// from it are exact. A matrix outside the tolerance or with determinant -1 is a problem; the
// projection is stored anyway so downstream code always holds a proper rotation.
void accept_rotation(FileChecker& fc, const Path& at, const Eigen::Matrix3d& R, double tolerance,
                     Eigen::Matrix3d& out) {
  if (!R.allFinite()) return;  // as_matrix() reported the entry
  const double err = geom::orthonormality_error(R);
  const double det = R.determinant();
  // `!(err <= tolerance)`: an error that overflowed to NaN is a problem too.
  if (!(err <= tolerance)) {
    fc.problem(at, "not orthonormal: max |R^T R - I| = " + format_double(err) +
                       " exceeds the tolerance " + format_double(tolerance) +
                       (det < 0 ? " (and determinant " + format_double(det) + ")" : ""));
  } else if (det < 0) {
    fc.problem(at, "a reflection, not a rotation: determinant " + format_double(det));
  }
  const Eigen::Matrix3d P = geom::nearest_rotation(R);
  if (P.allFinite()) out = P;
}

// `translation_range`: the sane range of each translation entry (validate.h).
void read_rigid(FileChecker& fc, dom::object o, const Path& p, double tolerance, const Range& translation_range,
                geom::Rigid3& T) {
  dom::element e;
  std::array<double, 9> r{};
  const Path rp = p.key("rotation");
  if (fc.member(o, p, "rotation", e) && fc.as_matrix(e, rp, 3, 3, r)) {
    const Eigen::Matrix3d R =
        Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(r.data());
    accept_rotation(fc, rp, R, tolerance, T.R);
  }
  std::array<double, 3> t{};
  const Path tp = p.key("translation");
  if (fc.member(o, p, "translation", e) && fc.as_matrix(e, tp, 3, 1, t)) {
    bool ok = true;
    for (size_t i = 0; i < 3; ++i) ok = fc.in_range(tp.index(i), t[i], translation_range) && ok;
    if (ok) T.t = Eigen::Vector3d(t[0], t[1], t[2]);
  }
}

void read_rigid_file(FileChecker& fc, dom::element root, double tolerance, const Range& translation_range,
                     geom::Rigid3& T) {
  const Path rp;
  dom::object o;
  if (fc.as_object(root, rp, o)) read_rigid(fc, o, rp, tolerance, translation_range, T);
}

// The roadside virtuallidar_to_camera: in the release a general 3x3 (det about 0.83, entries
// such as -1.0012), the authors' combined projection, used as it is for LiDAR -> camera. Only
// finite, sane entries and an invertible matrix are required; its determinant is shown by inspect.
void read_projection_file(FileChecker& fc, dom::element root, geom::Affine3& T) {
  const Path rp;
  dom::object o;
  if (!fc.as_object(root, rp, o)) return;
  dom::element e;
  std::array<double, 9> r{};
  const Path mp = rp.key("rotation");
  if (fc.member(o, rp, "rotation", e) && fc.as_matrix(e, mp, 3, 3, r)) {
    bool ok = true;
    for (size_t i = 0; i < 9; ++i) ok = fc.in_range(mp.index(i), r[i], ranges::kProjectionEntry) && ok;
    const Eigen::Matrix3d A = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(r.data());
    const double det = A.determinant();
    if (ok && !(std::abs(det) > 1e-9)) {
      fc.problem(mp, "singular: determinant " + format_double(det) + " (expected an invertible 3x3)");
      ok = false;
    }
    if (ok) T.A = A;
  }
  std::array<double, 3> t{};
  const Path tp = rp.key("translation");
  if (fc.member(o, rp, "translation", e) && fc.as_matrix(e, tp, 3, 1, t)) {
    bool ok = true;
    for (size_t i = 0; i < 3; ++i) ok = fc.in_range(tp.index(i), t[i], ranges::kSensorTranslation) && ok;
    if (ok) T.t = Eigen::Vector3d(t[0], t[1], t[2]);
  }
}

// lidar_to_novatel is wrapped in "transform" in the release; several DAIR tools also accept
// the bare form (`if 'transform' in calib`), and so do we.
void read_lidar_to_novatel(FileChecker& fc, dom::element root, double tolerance, geom::Rigid3& T) {
  const Path rp;
  dom::object o;
  if (!fc.as_object(root, rp, o)) return;
  dom::element e;
  if (!fc.member(o, rp, "transform", e, false)) {
    read_rigid(fc, o, rp, tolerance, ranges::kSensorTranslation, T);
    return;
  }
  const Path tp = rp.key("transform");
  dom::object to;
  if (fc.as_object(e, tp, to)) read_rigid(fc, to, tp, tolerance, ranges::kSensorTranslation, T);
}

// cam_K (9 values) or a 3x4 P whose left 3x3 is K; UniV2X tries P first, as we do.
void read_intrinsics(FileChecker& fc, dom::element root, Intrinsics& k) {
  const Path rp;
  dom::object o;
  if (!fc.as_object(root, rp, o)) return;
  dom::element e;
  if (fc.member(o, rp, "P", e, false)) {
    std::array<double, 12> P{};
    if (fc.as_matrix(e, rp.key("P"), 3, 4, P)) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) k.K(r, c) = P[static_cast<size_t>(4 * r + c)];
      k.from_P = true;
    }
  } else if (fc.member(o, rp, "cam_K", e, false)) {
    std::array<double, 9> K{};
    if (fc.as_matrix(e, rp.key("cam_K"), 3, 3, K))
      k.K = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(K.data());
  } else {
    fc.problem(rp.key("cam_K"), "required key missing (and no 3x4 P either)");
  }
  const Path kp = rp.key(k.from_P ? "P" : "cam_K");
  const int row = k.from_P ? 4 : 3;  // entries per row as stored
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      if (!fc.in_range(kp.index(static_cast<size_t>(row * r + c)), k.K(r, c), ranges::kIntrinsic)) k.K(r, c) = 0;
  for (int i = 0; i < 2; ++i)
    if (!(k.K(i, i) > 0))
      fc.problem(kp.index(static_cast<size_t>((row + 1) * i)),
                 "expected a positive focal length, found " + format_double(k.K(i, i)));
  if (fc.member(o, rp, "cam_D", e, false)) {
    const Path dp = rp.key("cam_D");
    dom::array a;
    if (fc.as_array(e, dp, a)) {
      k.D.assign(a.size(), 0.0);
      size_t i = 0;
      for (dom::element v : a) {
        if (fc.as_number(v, dp.index(i), k.D[i]) && !fc.in_range(dp.index(i), k.D[i], ranges::kDistortion))
          k.D[i] = 0;
        ++i;
      }
    }
  }
}

void read_numbers_of(FileChecker& fc, dom::object o, const Path& p, std::string_view key, const Range& range,
                     std::initializer_list<std::pair<std::string_view, double*>> fields) {
  dom::element e;
  dom::object inner;
  const Path ip = p.key(key);
  if (!fc.member(o, p, key, e) || !fc.as_object(e, ip, inner)) return;
  for (const auto& [name, out] : fields) fc.get_number(inner, ip, name, *out, range);
}

void check_state(FileChecker& fc, const Path& p, std::string_view key, int v) {
  fc.in_range(p.key(key), v, ranges::kState);
}

// `image_box`: the 2d_box is a box in this side's image (side labels). A cooperative label's
// 2d_box is not (an `inf` object's reads xmin -23627.6, ymin -185581.3 in the release): it is
// read as numbers, never range-checked, and never drawn.
void read_label_fields(FileChecker& fc, dom::object o, const Path& p, Label& l, bool image_box) {
  if (fc.get_string(o, p, "token", l.token))
    if (std::string why = token_problem(l.token); !why.empty()) fc.problem(p.key("token"), why);
  std::string type;
  if (fc.get_string(o, p, "type", type)) {
    if (auto c = parse_class(type)) {
      l.type = *c;
    } else {
      fc.problem(p.key("type"),
                 "unknown class " + in_quotes(type) +
                     " (expected one of Car, Truck, Van, Bus, Pedestrian, Cyclist, Tricyclist, "
                     "Motorcyclist, Barrowlist, TrafficCone)");
    }
  }
  // The release has no tracking for TrafficCone (format spec §3.1); what its track_id holds is
  // unconfirmed, so only cones may leave it out.
  // Track ids key the tracks of a sequence: digits ("-1" only for a cone, whose value is
  // unconfirmed).
  const bool cone = l.type == ObjectClass::TrafficCone;
  if (fc.get_string(o, p, "track_id", l.track_id, !cone))
    if (std::string why = track_id_problem(l.track_id, cone); !why.empty()) fc.problem(p.key("track_id"), why);
  if (fc.get_int(o, p, "truncated_state", l.truncated_state)) check_state(fc, p, "truncated_state", l.truncated_state);
  if (fc.get_int(o, p, "occluded_state", l.occluded_state)) check_state(fc, p, "occluded_state", l.occluded_state);
  // alpha is not normalised on the vehicle side (4.69 occurs) and always 0 on the roadside; it
  // is not used, so only a finite number is required.
  fc.get_number(o, p, "alpha", l.alpha);
  const Range box_range = image_box ? ranges::kPixel : ranges::kAnyFinite;
  read_numbers_of(fc, o, p, "2d_box", box_range,
                  {{"xmin", &l.box2d.xmin},
                   {"ymin", &l.box2d.ymin},
                   {"xmax", &l.box2d.xmax},
                   {"ymax", &l.box2d.ymax}});
  if (image_box) {
    const Path bp = p.key("2d_box");
    if (l.box2d.xmin > l.box2d.xmax)
      fc.problem(bp.key("xmin"), "xmin " + format_double(l.box2d.xmin) + " is greater than xmax " +
                                     format_double(l.box2d.xmax));
    if (l.box2d.ymin > l.box2d.ymax)
      fc.problem(bp.key("ymin"), "ymin " + format_double(l.box2d.ymin) + " is greater than ymax " +
                                     format_double(l.box2d.ymax));
  }
  // By key: the release writes l, w, h (the format doc shows h, w, l).
  read_numbers_of(fc, o, p, "3d_dimensions", ranges::kLabelDimension, {{"h", &l.h}, {"w", &l.w}, {"l", &l.l}});
  read_numbers_of(fc, o, p, "3d_location", ranges::kLabelLocation,
                  {{"x", &l.center.x()}, {"y", &l.center.y()}, {"z", &l.center.z()}});
  fc.get_number(o, p, "rotation", l.yaw, ranges::kAngle);
}

void read_label_fields(FileChecker& fc, dom::object o, const Path& p, Label& l) {
  read_label_fields(fc, o, p, l, true);
}

void read_label_fields(FileChecker& fc, dom::object o, const Path& p, CoopLabel& l) {
  read_label_fields(fc, o, p, static_cast<Label&>(l), false);
  std::string side;
  if (fc.get_string(o, p, "from_side", side)) {
    if (auto s = parse_from_side(side))
      l.from_side = *s;
    else
      fc.problem(p.key("from_side"),
                 "unknown from_side " + in_quotes(side) + " (expected veh, inf or coop)");
  }
  fc.get_timestamp(o, p, "veh_pointcloud_timestamp", l.veh_pointcloud_timestamp);
  fc.get_timestamp(o, p, "inf_pointcloud_timestamp", l.inf_pointcloud_timestamp);
  fc.get_string(o, p, "veh_frame_id", l.veh_frame_id);
  fc.get_string(o, p, "inf_frame_id", l.inf_frame_id);
  for (const auto& [key, out] : {std::pair<std::string_view, std::string*>{"veh_track_id", &l.veh_track_id},
                                 {"inf_track_id", &l.inf_track_id}})
    if (fc.get_string(o, p, key, *out))
      if (std::string why = track_id_problem(*out, true); !why.empty()) fc.problem(p.key(key), why);
  for (const auto& [key, out] : {std::pair<std::string_view, std::string*>{"veh_token", &l.veh_token},
                                 {"inf_token", &l.inf_token}})
    if (fc.get_string(o, p, key, *out))
      if (std::string why = token_problem(*out); !why.empty()) fc.problem(p.key(key), why);
}

constexpr std::string_view kDuplicateTrackNote = "duplicate track_id in a side label file (later boxes dropped)";

bool tracked(const std::string& track_id) { return !track_id.empty() && track_id != "-1"; }

// The position in `kept` of a box with the same value of `member`, or -1.
template <class L, class M>
long same_as(const std::vector<L>& kept, const L& l, std::string M::*member) {
  for (size_t k = 0; k < kept.size(); ++k)
    if (kept[k].*member == l.*member) return static_cast<long>(k);
  return -1;
}

// A later box that repeats a kept one's token, track id (or, cooperatively, side token):
// true after reporting it. The release's side label files repeat track ids within a frame (the
// official UniV2X tooling keeps the first): counted in `notes`, not a problem. Everything else
// would attach the wrong box to a track or a match, so it is a problem.
template <class L>
bool repeats_a_kept_box(FileChecker& fc, const Path& p, const std::vector<L>& kept,
                        const std::vector<size_t>& kept_at, const L& l, std::vector<ReaderNote>& notes) {
  const auto where = [&](long k) { return " (first at [" + std::to_string(kept_at[static_cast<size_t>(k)]) + "])"; };
  if (long k = same_as(kept, l, &L::token); k >= 0) {
    fc.problem(p.key("token"), "duplicate token " + in_quotes(l.token) + where(k));
    return true;
  }
  if (tracked(l.track_id)) {
    if (long k = same_as(kept, l, &L::track_id); k >= 0) {
      if constexpr (std::is_same_v<L, CoopLabel>) {
        fc.problem(p.key("track_id"), "duplicate track_id " + in_quotes(l.track_id) + where(k) +
                                          ": two boxes of one track in one frame");
      } else {
        add_note(notes, kDuplicateTrackNote, fc.file() + ": field '" + p.key("track_id").str() + "'");
      }
      return true;
    }
  }
  if constexpr (std::is_same_v<L, CoopLabel>) {
    for (auto member : {&CoopLabel::veh_token, &CoopLabel::inf_token}) {
      if (l.*member == "-1") continue;
      if (long k = same_as(kept, l, member); k >= 0) {
        fc.problem(p.key(member == &CoopLabel::veh_token ? "veh_token" : "inf_token"),
                   "duplicate side token " + in_quotes(l.*member) + where(k) + ": one side box matched twice");
        return true;
      }
    }
  }
  return false;
}

// A label file is an array of boxes. A box with any problem is left out (a box with a guessed
// class or centre would mislead every later stage); the problem list says which and why.
struct NoExtraCheck {
  void operator()(FileChecker&, const Path&, const Label&) const {}
};

// `extra(fc, path, box)` checks a box against the rest of the tree (a cooperative box against
// its pair's frames); a problem it records leaves the box out like any other.
template <class L, class Extra = NoExtraCheck>
void read_label_file(FileChecker& fc, dom::element root, std::vector<L>& out, std::vector<ReaderNote>& notes,
                     Extra extra = {}) {
  const Path rp;
  dom::array a;
  if (!fc.as_array(root, rp, a)) return;
  out.reserve(a.size());
  std::vector<size_t> kept_at;
  size_t i = 0;
  for (dom::element e : a) {
    const size_t at = i;
    const Path p = rp.index(i++);
    dom::object o;
    const size_t before = fc.problem_count();  // a duplicate key (as_object) leaves the box out too
    if (!fc.as_object(e, p, o)) continue;
    L l;
    read_label_fields(fc, o, p, l);
    if (fc.problem_count() == before) extra(fc, p, l);
    if (fc.problem_count() != before || repeats_a_kept_box(fc, p, out, kept_at, l, notes)) continue;
    out.push_back(std::move(l));
    kept_at.push_back(at);
  }
}

// ---------------------------------------------------------------------------------------------
// Per-frame work (run on the worker threads; each touches only its own frame and problems)

// A cooperative box must agree with its pair: its frame ids are the pair's, its timestamps are
// the frames' point-cloud times, and a side token names a box of that side's label file. Each
// disagreement, as the adversarial trees showed, would attach the wrong side box or time.
constexpr std::string_view kFixedAwayNote =
    "cooperative box naming a side box the label fixes deleted (kept, its side view absent)";

struct PairCheck {
  const Dataset& ds;
  const CoopPair& pair;
  const LabelFixes& fixes;
  std::vector<ReaderNote>& notes;

  // Whether the label fixes deleted `token` from `side`'s label file of `frame`.
  bool deleted_by_fixes(FixSide side, const std::string& frame, const std::string& token) const {
    if (const std::vector<size_t>* idx = fixes.of(side, frame))
      for (size_t i : *idx)
        if (!fixes.fixes[i].new_type && fixes.fixes[i].token == token) return true;
    return false;
  }

  template <class L>
  static bool has_token(const std::vector<L>& labels, const std::string& token) {
    for (const auto& l : labels)
      if (l.token == token) return true;
    return false;
  }

  void operator()(FileChecker& fc, const Path& p, const CoopLabel& l) const {
    const VehicleFrame* vf = ds.find_vehicle(pair.vehicle_frame);
    const InfraFrame* inf = ds.find_infra(pair.infrastructure_frame);
    // A pair naming a frame its side does not list was reported on the pair; no cascade here.
    if (vf != nullptr && l.veh_frame_id != "-1" && l.veh_frame_id != pair.vehicle_frame)
      fc.problem(p.key("veh_frame_id"), "expected the pair's vehicle frame " + in_quotes(pair.vehicle_frame) +
                                            " (the file's name), found " + in_quotes(l.veh_frame_id));
    if (inf != nullptr && l.inf_frame_id != "-1" && l.inf_frame_id != pair.infrastructure_frame)
      fc.problem(p.key("inf_frame_id"), "expected the pair's infrastructure frame " +
                                            in_quotes(pair.infrastructure_frame) + ", found " +
                                            in_quotes(l.inf_frame_id));
    if (vf != nullptr && vf->pointcloud_timestamp > 0 && l.veh_pointcloud_timestamp != vf->pointcloud_timestamp)
      fc.problem(p.key("veh_pointcloud_timestamp"),
                 "expected " + std::to_string(vf->pointcloud_timestamp) + " (the pointcloud_timestamp of vehicle frame " +
                     in_quotes(pair.vehicle_frame) + "), found " + std::to_string(l.veh_pointcloud_timestamp));
    if (inf != nullptr && inf->pointcloud_timestamp > 0 && l.inf_pointcloud_timestamp != inf->pointcloud_timestamp)
      fc.problem(p.key("inf_pointcloud_timestamp"),
                 "expected " + std::to_string(inf->pointcloud_timestamp) +
                     " (the pointcloud_timestamp of infrastructure frame " + in_quotes(pair.infrastructure_frame) +
                     "), found " + std::to_string(l.inf_pointcloud_timestamp));
    const auto where = [&](std::string_view key) { return fc.file() + ": field '" + p.key(key).str() + "'"; };
    // A side frame with a problem may have lost the box named (reported there already).
    if (vf != nullptr && !vf->has_problems && l.veh_token != "-1" && !has_token(vf->labels_lidar, l.veh_token) &&
        !has_token(vf->labels_camera, l.veh_token)) {
      if (deleted_by_fixes(FixSide::Vehicle, pair.vehicle_frame, l.veh_token))
        add_note(notes, kFixedAwayNote, where("veh_token"));
      else
        fc.problem(p.key("veh_token"), "dangling: no box of vehicle frame " + in_quotes(pair.vehicle_frame) +
                                         " has the token " + in_quotes(l.veh_token));
    }
    if (inf != nullptr && !inf->has_problems && l.inf_token != "-1" && !has_token(inf->labels_virtuallidar, l.inf_token) &&
        !has_token(inf->labels_camera, l.inf_token)) {
      if (deleted_by_fixes(FixSide::Infra, pair.infrastructure_frame, l.inf_token))
        add_note(notes, kFixedAwayNote, where("inf_token"));
      else
        fc.problem(p.key("inf_token"), "dangling: no box of infrastructure frame " +
                                           in_quotes(pair.infrastructure_frame) + " has the token " +
                                           in_quotes(l.inf_token));
    }
  }
};

struct FrameLoader {
  const Dataset* ds;  // read by the cooperative checks, once every side frame is loaded
  const ReadOptions& options;
  JsonFileParser& parser;
  const LabelFixes& fixes;
  std::vector<char>& fix_applied;  // one per fix; each fix's frame is loaded by one task only

  // Parses side/rel and hands the root element to `fn`. Unsafe or empty paths were reported on
  // data_info.json and are skipped here.
  template <class Fn>
  void with_file(std::string_view side, const std::string& rel, std::vector<Problem>& out,
                 Fn&& fn) {
    if (!unsafe_path_reason(rel).empty()) return;
    FileChecker fc(join(side, rel), out);
    dom::element doc;
    if (parser.parse(fc, doc)) fn(fc, doc);
  }

  bool present(std::string_view side, const std::string& rel) const {
    return options.check_media && unsafe_path_reason(rel).empty() &&
           parser.is_regular_file(join(side, rel));
  }

  void load(VehicleFrame& f, std::vector<Problem>& out, std::vector<ReaderNote>& notes) {
    const double tol = options.rotation_tolerance;
    VehicleCalib& c = f.calib;
    with_file(kVehicleSide, f.calib_camera_intrinsic_path, out,
              [&](FileChecker& fc, dom::element d) { read_intrinsics(fc, d, c.intrinsics); });
    with_file(
        kVehicleSide, f.calib_lidar_to_camera_path, out,
        [&](FileChecker& fc, dom::element d) {
          read_rigid_file(fc, d, tol, ranges::kSensorTranslation, c.lidar_to_camera);
        });
    with_file(kVehicleSide, f.calib_lidar_to_novatel_path, out,
              [&](FileChecker& fc, dom::element d) {
                read_lidar_to_novatel(fc, d, tol, c.lidar_to_novatel);
              });
    with_file(
        kVehicleSide, f.calib_novatel_to_world_path, out,
        [&](FileChecker& fc, dom::element d) {
          read_rigid_file(fc, d, tol, ranges::kWorldTranslation, c.novatel_to_world);
        });
    if (options.load_labels) {
      with_file(kVehicleSide, f.label_lidar_std_path, out,
                [&](FileChecker& fc, dom::element d) { read_label_file(fc, d, f.labels_lidar, notes); });
      apply_label_fixes(fixes, FixSide::Vehicle, f.frame_id, f.labels_lidar, fix_applied);
      with_file(kVehicleSide, f.label_camera_std_path, out,
                [&](FileChecker& fc, dom::element d) { read_label_file(fc, d, f.labels_camera, notes); });
    }
    f.image_present = present(kVehicleSide, f.image_path);
    f.pointcloud_present = present(kVehicleSide, f.pointcloud_path);
  }

  void load(InfraFrame& f, std::vector<Problem>& out, std::vector<ReaderNote>& notes) {
    const double tol = options.rotation_tolerance;
    InfraCalib& c = f.calib;
    with_file(kInfraSide, f.calib_camera_intrinsic_path, out,
              [&](FileChecker& fc, dom::element d) { read_intrinsics(fc, d, c.intrinsics); });
    with_file(kInfraSide, f.calib_virtuallidar_to_camera_path, out,
              [&](FileChecker& fc, dom::element d) {
                read_projection_file(fc, d, c.virtuallidar_to_camera);
              });
    with_file(kInfraSide, f.calib_virtuallidar_to_world_path, out,
              [&](FileChecker& fc, dom::element d) {
                read_rigid_file(fc, d, tol, ranges::kWorldTranslation, c.virtuallidar_to_world);
              });
    if (options.load_labels) {
      with_file(kInfraSide, f.label_lidar_std_path, out, [&](FileChecker& fc, dom::element d) {
        read_label_file(fc, d, f.labels_virtuallidar, notes);
      });
      apply_label_fixes(fixes, FixSide::Infra, f.frame_id, f.labels_virtuallidar, fix_applied);
      with_file(kInfraSide, f.label_camera_std_path, out,
                [&](FileChecker& fc, dom::element d) { read_label_file(fc, d, f.labels_camera, notes); });
    }
    f.image_present = present(kInfraSide, f.image_path);
    f.pointcloud_present = present(kInfraSide, f.pointcloud_path);
  }

  void load(CoopPair& p, std::vector<Problem>& out, std::vector<ReaderNote>& notes) {
    // A malformed vehicle frame id was reported and names no file ("0/../x" would otherwise
    // open cooperative/x.json).
    if (!options.load_labels || !frame_id_problem(p.vehicle_frame).empty()) return;
    with_file(kCoopSide, "label/" + p.vehicle_frame + ".json", out,
              [&](FileChecker& fc, dom::element d) {
                read_label_file(fc, d, p.labels, notes, PairCheck{*ds, p, fixes, notes});
              });
    apply_label_fixes(fixes, FixSide::Coop, p.vehicle_frame, p.labels, fix_applied);
  }
};

// Runs fn(task) for task in [0, count) on `threads` threads pulling from one atomic counter.
// The first exception (only std::bad_alloc is expected) stops the others and is rethrown.
template <class MakeWorker>
void run_pool(size_t count, int threads, MakeWorker make_worker) {
  std::atomic<size_t> next{0};
  std::exception_ptr failure;
  std::mutex failure_mutex;
  const auto body = [&] {
    try {
      auto work = make_worker();
      for (size_t t; (t = next.fetch_add(1, std::memory_order_relaxed)) < count;) work(t);
    } catch (...) {
      const std::lock_guard lock(failure_mutex);
      if (!failure) failure = std::current_exception();
      next.store(count);
    }
  };
  const size_t n = std::min(count, static_cast<size_t>(std::max(threads, 1)));
  if (n <= 1) {
    body();
  } else {
    std::vector<std::thread> pool;
    pool.reserve(n - 1);
    for (size_t i = 1; i < n; ++i) pool.emplace_back(body);
    body();
    for (auto& t : pool) t.join();
  }
  if (failure) std::rethrow_exception(failure);
}

std::vector<std::string> list_maps(const fs::path& root, std::vector<Problem>& problems) {
  std::vector<std::string> maps;
  std::error_code ec;
  const fs::path dir = root / "maps";
  if (!fs::exists(dir, ec)) return maps;  // maps are optional for reading; the summary shows none
  fs::directory_iterator it(dir, ec);
  if (ec) {
    problems.push_back({"maps", "", "cannot list: " + ec.message()});
    return maps;
  }
  for (const auto& entry : it) {
    std::error_code fe;
    if (entry.path().extension() == ".json" && entry.is_regular_file(fe))
      maps.push_back(entry.path().stem().string());
  }
  std::sort(maps.begin(), maps.end());
  return maps;
}

void append(std::vector<Problem>& to, std::vector<Problem>&& from) {
  to.insert(to.end(), std::make_move_iterator(from.begin()), std::make_move_iterator(from.end()));
}

}  // namespace

Dataset read_dataset(const fs::path& root, const ReadOptions& options) {
  // An option, not input: a NaN tolerance would silently turn the orthonormality check off.
  if (!(options.rotation_tolerance >= 0) || !std::isfinite(options.rotation_tolerance))
    throw std::invalid_argument("rotation tolerance must be a finite number >= 0, found " +
                                format_double(options.rotation_tolerance));
  Dataset ds;
  ds.root = root.string();
  const std::string root_str = ds.root.empty() ? std::string(".") : ds.root;

  // 1. The three data_info.json files, on this thread (one parse each; small next to the rest).
  std::vector<Problem> info_problems;
  std::vector<size_t> veh_json, inf_json, coop_json;
  {
    JsonFileParser jp(root_str);
    FileChecker vfc(join(kVehicleSide, "data_info.json"), info_problems);
    read_data_info(jp, vfc, ds.vehicle, veh_json, read_vehicle_record);
    index_frames(vfc, ds.vehicle, veh_json, ds.vehicle_index);
    check_timestamps(vfc, ds.vehicle, veh_json);
    check_num_frames(vfc, ds.vehicle, veh_json);

    FileChecker ifc(join(kInfraSide, "data_info.json"), info_problems);
    read_data_info(jp, ifc, ds.infra, inf_json, read_infra_record);
    index_frames(ifc, ds.infra, inf_json, ds.infra_index);
    check_timestamps(ifc, ds.infra, inf_json);

    FileChecker cfc(join(kCoopSide, "data_info.json"), info_problems);
    read_data_info(jp, cfc, ds.coop, coop_json, [&](FileChecker& f, dom::object o, const Path& p, CoopPair& c) {
      read_coop_record(f, o, p, c, ds.notes);
    });
    check_coop_pairs(cfc, ds, coop_json);
  }

  // The label fixes, before any label file is read.
  LabelFixes fixes;
  if (!options.label_fixes.empty()) {
    fixes = load_label_fixes(options.label_fixes, info_problems);
    ds.label_fixes.file = fixes.file;
    ds.label_fixes.sha256 = fixes.sha256;
    ds.label_fixes.entries = fixes.fixes.size();
  }
  std::vector<char> fix_applied(fixes.fixes.size(), 0);

  // 2. Every per-frame file on a pool of threads. Each task collects its own problems; they are
  //    merged in task order so the result does not depend on the thread count or scheduling.
  //    The side frames first, then the pairs, whose boxes are checked against the side frames.
  const size_t nv = ds.vehicle.size(), ni = ds.infra.size(), nc = ds.coop.size();
  std::vector<std::vector<Problem>> task_problems(nv + ni + nc);
  std::vector<std::vector<ReaderNote>> task_notes(nv + ni + nc);
  int threads = options.threads;
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const auto run_tasks = [&](size_t first, size_t count) {
    run_pool(count, threads, [&] {
      // Per thread: one parser and one buffer, reused for every file this thread reads.
      return [&, parser = std::make_shared<JsonFileParser>(root_str)](size_t k) {
        const size_t t = first + k;
        FrameLoader loader{&ds, options, *parser, fixes, fix_applied};
        if (t < nv)
          loader.load(ds.vehicle[t], task_problems[t], task_notes[t]);
        else if (t < nv + ni)
          loader.load(ds.infra[t - nv], task_problems[t], task_notes[t]);
        else
          loader.load(ds.coop[t - nv - ni], task_problems[t], task_notes[t]);
      };
    });
  };
  run_tasks(0, nv + ni);
  // Marked before the pairs are read: a box a side file lost to a problem is reported once,
  // not again as every cooperative reference to it.
  for (size_t t = 0; t < nv + ni; ++t) {
    if (task_problems[t].empty()) continue;
    if (t < nv)
      ds.vehicle[t].has_problems = true;
    else
      ds.infra[t - nv].has_problems = true;
  }
  run_tasks(nv + ni, nc);
  for (size_t t = nv + ni; t < task_problems.size(); ++t)
    if (!task_problems[t].empty()) ds.coop[t - nv - ni].has_problems = true;
  ds.problems = std::move(info_problems);
  for (auto& tp : task_problems) append(ds.problems, std::move(tp));
  for (auto& tn : task_notes)
    for (auto& n : tn) {
      auto it = std::find_if(ds.notes.begin(), ds.notes.end(), [&](const ReaderNote& m) { return m.what == n.what; });
      if (it == ds.notes.end())
        ds.notes.push_back(std::move(n));
      else
        it->count += n.count;
    }
  for (const char a : fix_applied) ++(a ? ds.label_fixes.applied : ds.label_fixes.not_found);
  ds.maps = list_maps(root, ds.problems);
  return ds;
}

}  // namespace covlm::spd
