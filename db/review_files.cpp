#include "db/review_files.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/util/json_strict.h"
#include "builder/util/utf8.h"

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

// RFC 4180: quoted fields may hold commas, line breaks and doubled quotes. Anything else is an
// error naming the line: a quote inside an unquoted field, text after a closing quote, a quote
// left open at the end of the file. Blank lines are skipped.
std::vector<CsvRow> parse_csv(const std::string& text, const std::string& path, std::string& error) {
  std::vector<CsvRow> rows(1);
  rows.back().line = 1;
  std::string field;
  bool quoted = false, was_quoted = false;
  int line = 1, quote_line = 0;
  auto fail = [&](int at, const std::string& m) {
    error = path + ":" + std::to_string(at) + ": " + m;
    return std::vector<CsvRow>();
  };
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') field.push_back('"'), ++i;
      else if (c == '"') quoted = false, was_quoted = true;
      else {
        if (c == '\n') ++line;
        field.push_back(c);
      }
    } else if (c == ',') {
      rows.back().fields.push_back(field);
      field.clear();
      was_quoted = false;
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      rows.back().fields.push_back(field);
      field.clear();
      was_quoted = false;
      rows.push_back({{}, ++line});
    } else if (was_quoted) {
      return fail(line, "text after a closing quote (a quoted field ends at a comma or the line's end)");
    } else if (c == '"') {
      if (!field.empty()) return fail(line, "a quote inside an unquoted field (quote the whole field and double the quote)");
      quoted = true;
      quote_line = line;
    } else {
      field.push_back(c);
    }
  }
  if (quoted) return fail(quote_line, "a quoted field is never closed");
  if (!field.empty() || was_quoted || !rows.back().fields.empty()) rows.back().fields.push_back(field);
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

// The fields a decision file may carry; anything else is more likely a typo than data.
const std::set<std::string>& known_fields() {
  static const std::set<std::string> k = {"item_id", "reviewer",       "verdict",         "categories", "note",
                                          "decided_at", "version",     "content_sha256",  "override_checks",
                                          "uid",      "retracted_at",  "round",           "source",     "audit"};
  return k;
}

std::string known_field_list() {
  std::string out;
  for (const auto& k : known_fields()) out += (out.empty() ? "" : ", ") + k;
  return out;
}

// The leading characters that make a spreadsheet read a cell as a formula.
bool formula_lead(char c) { return c == '=' || c == '+' || c == '-' || c == '@' || c == '\t' || c == '\r'; }

// Undoes the export's neutralisation: "'=SUM(A1)" was written for "=SUM(A1)".
std::string csv_cell_text(std::string v) {
  if (v.size() >= 2 && v[0] == '\'' && (formula_lead(v[1]) || v[1] == '\'')) v.erase(0, 1);
  return v;
}

// The fields of one row as text, whatever the file's format.
using Row = std::map<std::string, std::string>;

void to_input(const Row& r, const std::string& where, const std::string& default_reviewer, bool audit,
              DecisionFile& out) {
  auto get = [&](const char* k) {
    auto it = r.find(k);
    return it == r.end() ? std::string() : it->second;
  };
  std::vector<std::string> bad;
  for (const auto& [k, v] : r)
    if (const size_t at = utf8_invalid_at(v); at != std::string::npos)
      bad.push_back("field '" + k + "': not valid UTF-8 (byte " + std::to_string(at + 1) + " of the field)");
  if (!bad.empty()) {
    for (const auto& b : bad) out.errors.push_back(where + ": " + b);
    return;
  }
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
  d.source = "import";
  // An exported audit row says so; without the field, --audit decides.
  const std::string a = get("audit");
  if (a == "true" || a == "1") d.audit = true;
  else if (a == "false" || a == "0") d.audit = false;
  else if (a.empty()) d.audit = audit;
  else bad.push_back("field 'audit': expected true or false, got '" + a + "'");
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
  DecisionFile out;
  const bool is_csv = path.size() >= 4 && path.substr(path.size() - 4) == ".csv";
  if (is_csv) {
    std::string error;
    const auto rows = parse_csv(text, path, error);
    if (!error.empty()) {
      out.errors.push_back(error);
      return out;
    }
    if (rows.empty()) {
      out.errors.push_back(path + ":1: empty file (expected a header row and at least one decision)");
      return out;
    }
    const auto& header = rows[0].fields;
    std::set<std::string> seen;
    for (const auto& h : header) {
      if (!seen.insert(h).second) out.errors.push_back(path + ":1: header: column '" + h + "' appears twice");
      else if (!known_fields().count(h))
        out.errors.push_back(path + ":1: header: unknown column '" + h + "' (expected " + known_field_list() + ")");
    }
    for (const char* need : {"item_id", "verdict"})
      if (!seen.count(need)) out.errors.push_back(path + ":1: header: expected a column '" + need + "'");
    if (!out.errors.empty()) return out;
    if (rows.size() == 1) out.errors.push_back(path + ":1: a header row and no decisions");
    for (size_t r = 1; r < rows.size(); ++r) {
      const std::string where = path + ":" + std::to_string(rows[r].line);
      if (rows[r].fields.size() > header.size()) {
        out.errors.push_back(where + ": " + std::to_string(rows[r].fields.size()) + " fields, the header has " +
                             std::to_string(header.size()));
        continue;
      }
      Row row;
      for (size_t i = 0; i < rows[r].fields.size(); ++i) row[header[i]] = csv_cell_text(rows[r].fields[i]);
      to_input(row, where, default_reviewer, audit, out);
    }
    return out;
  }
  std::stringstream ss(text);
  int line_no = 0;
  for (std::string line; std::getline(ss, line);) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    if (const size_t at = utf8_invalid_at(line); at != std::string::npos) {
      out.errors.push_back(where + ": not valid UTF-8 (byte " + std::to_string(at + 1) + " of the line)");
      continue;
    }
    const json j = json::parse(line, nullptr, false);
    if (!j.is_object()) {
      out.errors.push_back(where + ": expected one JSON object per line");
      continue;
    }
    if (const std::string dup = duplicate_json_key(line); !dup.empty()) {
      out.errors.push_back(where + ": field '" + dup + "' appears twice");
      continue;
    }
    Row row;
    std::vector<std::string> unknown;
    for (const auto& [k, v] : j.items()) {
      if (!known_fields().count(k)) unknown.push_back(k);
      row[k] = field_text(v);
    }
    if (!unknown.empty()) {
      for (const auto& k : unknown)
        out.errors.push_back(where + ": unknown field '" + k + "' (expected " + known_field_list() + ")");
      continue;
    }
    to_input(row, where, default_reviewer, audit, out);
  }
  if (line_no == 0 || (out.decisions.empty() && out.errors.empty()))
    out.errors.push_back(path + ":1: empty file (expected one JSON object per line)");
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
  // Quoted, and a cell a spreadsheet would run as a formula gets a leading apostrophe (the
  // reader takes it off again).
  auto csv = [](const std::string& s) {
    std::string q = "\"";
    if (!s.empty() && (formula_lead(s[0]) || (s.size() >= 2 && s[0] == '\'' && (formula_lead(s[1]) || s[1] == '\''))))
      q += '\'';
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::string text;
  if (format == "csv")
    text = "item_id,version,reviewer,round,verdict,categories,note,source,decided_at,uid,content_sha256,override_checks,"
           "retracted_at,audit\n";
  for (const auto& d : ds) {
    if (format == "csv") {
      std::string cats;
      for (const auto& c : d.categories) cats += (cats.empty() ? "" : ";") + c;
      text += csv(d.item_id) + "," + std::to_string(d.version_no) + "," + csv(d.reviewer) + "," +
              std::to_string(d.round) + "," + d.verdict + "," + csv(cats) + "," + csv(d.note) + "," + d.source + "," +
              d.decided_at + "," + d.uid + "," + d.content_sha256 + "," + csv(d.override_checks) + "," + d.retracted_at + "," +
              (d.audit ? "true" : "false") + "\n";
    } else {
      nlohmann::ordered_json j = {{"item_id", d.item_id},       {"version", d.version_no},
                                  {"reviewer", d.reviewer},     {"round", d.round},
                                  {"verdict", d.verdict},       {"categories", d.categories},
                                  {"note", d.note},             {"source", d.source},
                                  {"decided_at", d.decided_at}, {"uid", d.uid},
                                  {"content_sha256", d.content_sha256}};
      if (!d.override_checks.empty()) j["override_checks"] = d.override_checks;
      if (!d.retracted_at.empty()) j["retracted_at"] = d.retracted_at;
      if (d.audit) j["audit"] = true;
      text += j.dump() + "\n";
    }
  }
  return text;
}

}  // namespace covlm::db
