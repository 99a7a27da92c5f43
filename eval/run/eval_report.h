// `covlm eval report RUN... --out DIR`: the paper's tables for one or more finished runs side by
// side, read from each run's run.json and scores.json (eval_run.h). CDQA: Valid / Best absent
// (named) / Shuffled / Delta for Overall, Overall by condition, every task and task group by
// condition; CP: L2 per horizon, FDE, delta FDE against valid, command and balanced accuracy,
// Parse % per condition. Written as report.md, report.json and figures/*.png.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace covlm::evalrun {

struct ReportFiles {
  std::string markdown;
  nlohmann::json json;
  std::vector<std::string> figures;  // paths written
};

// Throws std::runtime_error naming the run folder and file for a run that is not finished or
// not a covlm run; writes nothing then.
ReportFiles write_report(const std::vector<std::filesystem::path>& runs, const std::filesystem::path& out);

}  // namespace covlm::evalrun
