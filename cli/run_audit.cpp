// `covlm audit sample|adjudicate|report` and the audit membership check for `review mark --audit`.
#include <stdexcept>

#include "cli/review_hooks.h"

namespace covlm::cli {

int RunAudit(int, char**) { throw std::runtime_error("covlm audit is not wired yet"); }
void check_audit_items(db::Connection&, const std::vector<std::string>&) {}

}  // namespace covlm::cli
