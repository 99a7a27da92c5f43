// The audit report's figures, drawn with OpenCV's primitives and Hershey fonts only,
// so the same report gives the same pixels with no font files, GL stack or display involved.
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>

#include <opencv2/core.hpp>

#include "review/audit/audit_report.h"
#include "review/audit/audit_stats.h"

namespace covlm::audit {

// The 2x2 pass/reject table as a heat-mapped grid (shade by share of n) with counts, margins,
// and p_o, kappa and PABAK beneath.
cv::Mat agreement_table_figure(const AgreementStats& stats, const std::string& r1, const std::string& r2);

// One group of three bars per category: R1's flags, R2's flags, flagged by both.
cv::Mat category_agreement_figure(std::span<const CategoryRow> rows, const std::string& r1, const std::string& r2);

struct RateRow {
  std::string label;
  ProportionEstimate estimate;
};
// Point and Wilson whiskers per row (the first row is drawn as the overall estimate); an
// undefined row shows its reason instead.
cv::Mat error_rate_figure(std::span<const RateRow> rows);

struct AuditFigurePaths {
  std::filesystem::path agreement_table, category_agreement, error_rate;
};
inline constexpr const char* kAgreementTablePng = "agreement_table.png";
inline constexpr const char* kCategoryAgreementPng = "category_agreement.png";
inline constexpr const char* kErrorRatePng = "error_rate.png";

// Writes the three figures into out_dir (which must exist); throws std::runtime_error naming the
// file that could not be written.
AuditFigurePaths write_audit_figures(const AuditReport& report, const std::filesystem::path& out_dir);

}  // namespace covlm::audit
