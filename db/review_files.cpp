#include "db/review_files.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/util/sha256.h"

namespace covlm::db {
namespace {

using json = nlohmann::json;

std::vector<std::string> split_categories(const std::string& s) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == ';' || c == ',' || c == '|') {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else if (c != ' ' && c != '"' && c != '[' && c != ']') {
      cur.push_back(c);
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

struct CsvRow {
  std::vector<std::string> fields;
  int line = 0;  // where the row starts (a quoted field may span lines)
};

// RFC 4180: quoted fields may hold commas, line breaks and doubled quotes.
std::vector<CsvRow> parse_csv(const std::string& text) {
  std::vector<CsvRow> rows(1);
  rows.back().line = 1;
  std::string field;
  bool quoted = false;
  int line = 1;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') field.push_back('"'), ++i;
      else if (c == '"') quoted = false;
      else {
        if (c == '\n') ++line;
        field.push_back(c);
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      rows.back().fields.push_back(field);
      field.clear();
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      rows.back().fields.push_back(field);
      field.clear();
      rows.push_back({{}, ++line});
    } else {
      field.push_back(c);
    }
  }
  if (!field.empty() || !rows.back().fields.empty()) rows.back().fields.push_back(field);
  std::vector<CsvRow> kept;
  for (auto& r : rows)
    if (!(r.fields.empty() || (r.fields.size() == 1 && r.fields[0].empty()))) kept.push_back(std::move(r));
  return kept;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ReviewError(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The fields of one row as text, whatever the file's format.
using Row = std::map<std::string, std::string>;

void to_input(const Row& r, const std::string& where, const std::string& default_reviewer, bool audit,
              const std::string& file_sha, DecisionFile& out) {
  auto get = [&](const char* k) {
    auto it = r.find(k);
    return it == r.end() ? std::string() : it->second;
  };
  std::vector<std::string> bad;
  DecisionInput d;
  d.where = where;
  d.item_id = get("item_id");
  d.reviewer = get("reviewer").empty() ? default_reviewer : get("reviewer");
  const std::string verdict = get("verdict");
  if (verdict == "pass") d.verdict = Verdict::Pass;
  else if (verdict == "reject") d.verdict = Verdict::Reject;
  else bad.push_back("field 'verdict': expected pass or reject, got '" + verdict + "'");
  if (d.item_id.empty()) bad.push_back("field 'item_id': missing");
  if (d.reviewer.empty()) bad.push_back("field 'reviewer': missing (or pass --reviewer)");
  d.categories = split_categories(get("categories"));
  d.note = get("note");
  d.decided_at = get("decided_at");
  if (const std::string v = get("version"); !v.empty()) {
    try {
      size_t used = 0;
      const int n = std::stoi(v, &used);
      if (used != v.size() || n < 1) throw std::invalid_argument(v);
      d.version_no = n;
    } catch (const std::exception&) {
      bad.push_back("field 'version': expected a version number, got '" + v + "'");
    }
  }
  if (const std::string h = get("content_sha256"); !h.empty()) d.content_sha256 = h;
  d.override_checks = get("override_checks");
  d.retracted_at = get("retracted_at");
  d.uid = get("uid");
  // Without a uid or a time, the row is identified by the file's bytes and its line: the same
  // file twice is one import, the same row in a later file is a new decision.
  if (d.uid.empty() && d.decided_at.empty()) d.uid = sha256_hex(file_sha + "|" + where + "|" + json(r).dump());
  d.source = "import";
  d.audit = audit;
  if (!bad.empty()) {
    for (const auto& b : bad) out.errors.push_back(where + ": " + b);
    return;
  }
  out.decisions.push_back(std::move(d));
}

std::string field_text(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_null()) return "";
  if (v.is_array()) {
    std::string s;
    for (const auto& e : v) s += (s.empty() ? "" : ";") + field_text(e);
    return s;
  }
  return v.dump();
}

}  // namespace

DecisionFile read_decision_file(const std::string& path, const std::string& default_reviewer, bool audit) {
  std::string text = slurp(path);
  // Spreadsheet programs write a byte-order mark at the start of a UTF-8 CSV.
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.erase(0, 3);
  const std::string file_sha = sha256_hex(text);
  DecisionFile out;
  const bool is_csv = path.size() >= 4 && path.substr(path.size() - 4) == ".csv";
  if (is_csv) {
    const auto rows = parse_csv(text);
    if (rows.empty()) return out;
    const auto& header = rows[0].fields;
    for (const char* need : {"item_id", "verdict"})
      if (std::find(header.begin(), header.end(), need) == header.end()) {
        out.errors.push_back(path + ":1: header: expected a column '" + need + "'");
        return out;
      }
    for (size_t r = 1; r < rows.size(); ++r) {
      const std::string where = path + ":" + std::to_string(rows[r].line);
      if (rows[r].fields.size() > header.size()) {
        out.errors.push_back(where + ": " + std::to_string(rows[r].fields.size()) + " fields, the header has " +
                             std::to_string(header.size()));
        continue;
      }
      Row row;
      for (size_t i = 0; i < rows[r].fields.size(); ++i) row[header[i]] = rows[r].fields[i];
      to_input(row, where, default_reviewer, audit, file_sha, out);
    }
    return out;
  }
  std::stringstream ss(text);
  int line_no = 0;
  for (std::string line; std::getline(ss, line);) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    const json j = json::parse(line, nullptr, false);
    if (!j.is_object()) {
      out.errors.push_back(where + ": expected one JSON object per line");
      continue;
    }
    Row row;
    for (const auto& [k, v] : j.items()) row[k] = field_text(v);
    to_input(row, where, default_reviewer, audit, file_sha, out);
  }
  return out;
}

ImportReport import_decision_file(Connection& c, const std::string& path, const std::string& default_reviewer,
                                  bool audit, bool new_reviewers) {
  DecisionFile f = read_decision_file(path, default_reviewer, audit);
  for (auto& d : f.decisions) d.new_reviewer = new_reviewers;
  std::vector<std::string> errors = f.errors;
  // Validated even when some rows were unreadable, so one run names every bad row.
  for (auto& e : decision_errors(c, f.decisions)) errors.push_back(std::move(e));
  ImportReport rep;
  if (!errors.empty()) {
    std::stable_sort(errors.begin(), errors.end(), [](const std::string& a, const std::string& b) {
      auto line = [](const std::string& s) {
        const auto p = s.find(':');
        const auto q = s.find(':', p + 1);
        try {
          return std::stol(s.substr(p + 1, q - p - 1));
        } catch (...) {
          return 0L;
        }
      };
      return line(a) < line(b);
    });
    std::string m = path + ": " + std::to_string(errors.size()) + " bad row(s), nothing imported:";
    for (const auto& e : errors) m += "\n  " + e;
    throw ReviewError(m);
  }
  rep.imported = static_cast<int64_t>(record_decisions(c, f.decisions, &rep.already_present, &rep.retracted).size());
  return rep;
}

std::string decisions_text(const std::vector<Decision>& ds, const std::string& format) {
  auto csv = [](const std::string& s) {
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::string text;
  if (format == "csv")
    text = "item_id,version,reviewer,round,verdict,categories,note,source,decided_at,uid,content_sha256,override_checks,"
           "retracted_at\n";
  for (const auto& d : ds) {
    if (format == "csv") {
      std::string cats;
      for (const auto& c : d.categories) cats += (cats.empty() ? "" : ";") + c;
      text += csv(d.item_id) + "," + std::to_string(d.version_no) + "," + csv(d.reviewer) + "," +
              std::to_string(d.round) + "," + d.verdict + "," + csv(cats) + "," + csv(d.note) + "," + d.source + "," +
              d.decided_at + "," + d.uid + "," + d.content_sha256 + "," + csv(d.override_checks) + "," + d.retracted_at +
              "\n";
    } else {
      nlohmann::ordered_json j = {{"item_id", d.item_id},       {"version", d.version_no},
                                  {"reviewer", d.reviewer},     {"round", d.round},
                                  {"verdict", d.verdict},       {"categories", d.categories},
                                  {"note", d.note},             {"source", d.source},
                                  {"decided_at", d.decided_at}, {"uid", d.uid},
                                  {"content_sha256", d.content_sha256}};
      if (!d.override_checks.empty()) j["override_checks"] = d.override_checks;
      if (!d.retracted_at.empty()) j["retracted_at"] = d.retracted_at;
      text += j.dump() + "\n";
    }
  }
  return text;
}

}  // namespace covlm::db
