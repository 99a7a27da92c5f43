#include "review/sheet/sheet_history.h"

#include "db/drafts_db.h"
#include "db/review_db.h"

namespace covlm::review {

std::vector<SheetHistoryEntry> item_history(db::Connection& c, const std::string& item_id) {
  std::vector<SheetHistoryEntry> out;
  const auto current = db::current_version(c, item_id);
  for (int n = 1; current && n <= current->version_no; ++n) {
    const auto v = n == current->version_no ? current : db::item_version(c, item_id, n);
    if (!v) continue;
    std::string s = "v" + std::to_string(n) + " " + v->origin;
    if (!v->author.empty()) s += " by " + v->author;
    if (!v->drafter.empty() && v->origin != "corrected") {
      s += ", drafter " + v->drafter;
      const std::string& model = v->server_model.empty() ? v->model : v->server_model;
      if (!model.empty()) s += " (" + model + ")";
    }
    s += ", checks " + v->draft_status;
    if (!v->note.empty()) s += ": \"" + v->note + "\"";
    out.push_back({s, false});
  }
  for (const auto& d : db::decisions(c, item_id, false)) {
    std::string s = d.decided_at + "  " + d.reviewer + ": " + d.verdict + " v" + std::to_string(d.version_no);
    if (!d.categories.empty()) {
      s += " [";
      for (size_t i = 0; i < d.categories.size(); ++i) s += (i ? ", " : "") + d.categories[i];
      s += "]";
    }
    if (!d.override_checks.empty()) s += " overriding checks: \"" + d.override_checks + "\"";
    if (!d.note.empty()) s += " \"" + d.note + "\"";
    s += " (" + d.source + ")";
    if (!d.retracted_at.empty()) s += "  - retracted " + d.retracted_at;
    out.push_back({s, !d.retracted_at.empty()});
  }
  return out;
}

}  // namespace covlm::review
