#include "review/audit/audit_figures.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace covlm::audit {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kPaper(255, 255, 255), kInk(40, 40, 40), kMuted(115, 115, 115), kRule(200, 200, 200),
    kGrid(232, 232, 232);
// BGR of the usual categorical palette (blue, orange, green) and a red for the overall rate.
const cv::Scalar kR1(180, 119, 31), kR2(14, 127, 255), kBoth(44, 160, 44), kOverall(40, 39, 214);
const cv::Scalar kHeatHigh(156, 81, 8);

enum class Align { left, center, right };

int px(double v) { return static_cast<int>(std::lround(v)); }

int text_width(const std::string& s, double scale, int thickness = 1) {
  int baseline = 0;
  return cv::getTextSize(s, kFont, scale, thickness, &baseline).width;
}

// `at` is the baseline point the alignment refers to.
void text(cv::Mat& img, const std::string& s, cv::Point at, double scale, const cv::Scalar& color, int thickness = 1,
          Align align = Align::left) {
  const int w = text_width(s, scale, thickness);
  if (align == Align::center) at.x -= w / 2;
  if (align == Align::right) at.x -= w;
  cv::putText(img, s, at, kFont, scale, color, thickness, cv::LINE_AA);
}

// Long reviewer names and undefined reasons are shortened rather than run off the canvas.
std::string fit(const std::string& s, double scale, int max_width, int thickness = 1) {
  if (text_width(s, scale, thickness) <= max_width) return s;
  std::string t = s;
  while (!t.empty() && text_width(t + "..", scale, thickness) > max_width) t.pop_back();
  return t + "..";
}

std::vector<std::string> wrap(const std::string& s, double scale, int max_width) {
  std::vector<std::string> lines;
  std::string line, word;
  const auto flush_word = [&] {
    if (word.empty()) return;
    const std::string candidate = line.empty() ? word : line + " " + word;
    if (!line.empty() && text_width(candidate, scale) > max_width) {
      lines.push_back(line);
      line = word;
    } else {
      line = candidate;
    }
    word.clear();
  };
  for (char ch : s) {
    if (ch == ' ') flush_word();
    else word += ch;
  }
  flush_word();
  if (!line.empty()) lines.push_back(fit(line, scale, max_width));
  return lines;
}

cv::Scalar mix(const cv::Scalar& from, const cv::Scalar& to, double t) {
  return from * (1.0 - t) + to * t;
}

std::string percent(std::int64_t count, std::int64_t n) {
  if (n == 0) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f%%", 100.0 * static_cast<double>(count) / static_cast<double>(n));
  return buf;
}

// A tick step of 1, 2 or 5 times a power of ten giving at most about six ticks.
std::int64_t count_step(std::int64_t max_value) {
  std::int64_t step = 1;
  for (std::int64_t mag = 1;; mag *= 10) {
    for (std::int64_t m : {1, 2, 5}) {
      step = m * mag;
      if (max_value / step <= 6) return step;
    }
  }
}

void save_png(const cv::Mat& img, const std::filesystem::path& p) {
  bool ok = false;
  try {
    ok = cv::imwrite(p.string(), img, {cv::IMWRITE_PNG_COMPRESSION, 6});
  } catch (const cv::Exception& e) {
    throw std::runtime_error("cannot write " + p.string() + ": " + e.what());
  }
  if (!ok) throw std::runtime_error("cannot write " + p.string());
}

}  // namespace

cv::Mat agreement_table_figure(const AgreementStats& stats, const std::string& r1, const std::string& r2) {
  const AgreementTable& t = stats.table;
  const std::int64_t n = t.n();
  constexpr int W = 640, x0 = 230, y0 = 130, cw = 150, ch = 100, total_w = 90;
  std::vector<std::string> caption;
  for (const std::string& line :
       {"observed agreement p_o = " + format_statistic(stats.observed),
        "Cohen's kappa = " + format_statistic(stats.kappa) +
            (stats.kappa_ci95.defined ? ", 95% interval " + format_interval(stats.kappa_ci95) : ""),
        "PABAK = " + format_statistic(stats.pabak)})
    for (auto& l : wrap(line, 0.5, W - 40)) caption.push_back(l);
  const int caption_y = y0 + 2 * ch + 70;
  const int H = caption_y + static_cast<int>(caption.size()) * 24 + 10;
  cv::Mat img(H, W, CV_8UC3, kPaper);

  text(img, "Pass/reject agreement, n = " + std::to_string(n), {20, 34}, 0.7, kInk, 2);
  text(img, fit("R2 " + r2, 0.55, 2 * cw), {x0 + cw, y0 - 42}, 0.55, kInk, 1, Align::center);
  text(img, "pass", {x0 + cw / 2, y0 - 12}, 0.5, kMuted, 1, Align::center);
  text(img, "reject", {x0 + cw + cw / 2, y0 - 12}, 0.5, kMuted, 1, Align::center);
  text(img, "total", {x0 + 2 * cw + total_w / 2, y0 - 12}, 0.5, kMuted, 1, Align::center);
  text(img, fit("R1 " + r1, 0.55, x0 - 100), {20, y0 + ch + 6}, 0.55, kInk);
  text(img, "pass", {x0 - 12, y0 + ch / 2 + 6}, 0.5, kMuted, 1, Align::right);
  text(img, "reject", {x0 - 12, y0 + ch + ch / 2 + 6}, 0.5, kMuted, 1, Align::right);

  const std::int64_t cells[2][2] = {{t.a, t.b}, {t.c, t.d}};
  const char* names[2][2] = {{"a", "b"}, {"c", "d"}};
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 2; ++j) {
      const std::int64_t v = cells[i][j];
      const double share = n == 0 ? 0.0 : static_cast<double>(v) / static_cast<double>(n);
      const cv::Rect r(x0 + j * cw, y0 + i * ch, cw, ch);
      cv::rectangle(img, r, mix(kPaper, kHeatHigh, share), cv::FILLED);
      cv::rectangle(img, r, kRule, 1);
      const cv::Scalar fg = share > 0.45 ? kPaper : kInk;
      text(img, names[i][j], {r.x + 8, r.y + 20}, 0.45, fg);
      text(img, std::to_string(v), {r.x + cw / 2, r.y + ch / 2 + 8}, 1.1, fg, 2, Align::center);
      text(img, percent(v, n), {r.x + cw / 2, r.y + ch / 2 + 34}, 0.45, fg, 1, Align::center);
    }
  }
  // Margins: R1's row totals on the right, R2's column totals below.
  const std::int64_t rows[2] = {t.a + t.b, t.c + t.d}, cols[2] = {t.a + t.c, t.b + t.d};
  for (int i = 0; i < 2; ++i) {
    text(img, std::to_string(rows[i]), {x0 + 2 * cw + total_w / 2, y0 + i * ch + ch / 2 + 8}, 0.6, kMuted, 1,
         Align::center);
    text(img, std::to_string(cols[i]), {x0 + i * cw + cw / 2, y0 + 2 * ch + 28}, 0.6, kMuted, 1, Align::center);
  }
  text(img, std::to_string(n), {x0 + 2 * cw + total_w / 2, y0 + 2 * ch + 28}, 0.6, kInk, 1, Align::center);
  text(img, "total", {x0 - 12, y0 + 2 * ch + 28}, 0.5, kMuted, 1, Align::right);

  for (std::size_t i = 0; i < caption.size(); ++i)
    text(img, caption[i], {20, caption_y + static_cast<int>(i) * 24}, 0.5, kInk);
  return img;
}

cv::Mat category_agreement_figure(std::span<const CategoryRow> rows, const std::string& r1, const std::string& r2) {
  constexpr int W = 820, label_w = 290, bar_x = 320, bar_w = 400, top = 96, row_h = 66, bar_h = 14, bar_gap = 4;
  const int rows_n = static_cast<int>(rows.size());
  const int H = top + std::max(rows_n, 1) * row_h + 50;
  cv::Mat img(H, W, CV_8UC3, kPaper);
  text(img, "Issue categories flagged by each reviewer", {20, 34}, 0.7, kInk, 2);

  // Legend.
  int lx = 20;
  for (const auto& [label, color] : {std::pair{fit("R1 " + r1, 0.5, 200), kR1},
                                     std::pair{fit("R2 " + r2, 0.5, 200), kR2},
                                     std::pair{std::string("both"), kBoth}}) {
    cv::rectangle(img, cv::Rect(lx, 52, 16, 16), color, cv::FILLED);
    text(img, label, {lx + 22, 65}, 0.5, kInk);
    lx += 22 + text_width(label, 0.5) + 30;
  }

  std::int64_t max_flags = 1;
  for (const auto& r : rows) max_flags = std::max({max_flags, r.agreement.r1_flagged, r.agreement.r2_flagged});
  const std::int64_t step = count_step(max_flags);
  const std::int64_t axis_max = (max_flags + step - 1) / step * step;
  const auto x_of = [&](std::int64_t v) {
    return bar_x + px(static_cast<double>(bar_w) * static_cast<double>(v) / static_cast<double>(axis_max));
  };
  const int bottom = top + std::max(rows_n, 1) * row_h;
  for (std::int64_t v = 0; v <= axis_max; v += step) {
    cv::line(img, {x_of(v), top - 6}, {x_of(v), bottom}, kGrid, 1);
    text(img, std::to_string(v), {x_of(v), bottom + 20}, 0.45, kMuted, 1, Align::center);
  }
  cv::line(img, {bar_x, top - 6}, {bar_x, bottom}, kRule, 1);

  if (rows.empty()) text(img, "no issue categories", {bar_x + 10, top + 30}, 0.5, kMuted);
  for (int i = 0; i < rows_n; ++i) {
    const auto& row = rows[static_cast<std::size_t>(i)];
    const auto& a = row.agreement;
    const int y = top + i * row_h;
    text(img, fit(row.label, 0.5, label_w), {20, y + 20}, 0.5, kInk);
    text(img, "positive agreement " + (a.positive_agreement.defined ? format_statistic(a.positive_agreement) : "-"),
         {20, y + 42}, 0.42, kMuted);
    const std::int64_t values[3] = {a.r1_flagged, a.r2_flagged, a.both_flagged};
    const cv::Scalar colors[3] = {kR1, kR2, kBoth};
    for (int k = 0; k < 3; ++k) {
      const int by = y + 6 + k * (bar_h + bar_gap);
      if (values[k] > 0) cv::rectangle(img, cv::Rect(bar_x, by, x_of(values[k]) - bar_x, bar_h), colors[k], cv::FILLED);
      text(img, std::to_string(values[k]), {x_of(values[k]) + 6, by + bar_h - 2}, 0.42, kInk);
    }
    if (i + 1 < rows_n) cv::line(img, {20, y + row_h - 4}, {W - 20, y + row_h - 4}, kGrid, 1);
  }
  return img;
}

cv::Mat error_rate_figure(std::span<const RateRow> rows) {
  constexpr int W = 940, label_w = 200, plot_x = 240, plot_w = 400, text_x = 664, top = 80, row_h = 34;
  const int rows_n = static_cast<int>(rows.size());
  const int bottom = top + std::max(rows_n, 1) * row_h;
  const int H = bottom + 70;
  cv::Mat img(H, W, CV_8UC3, kPaper);
  text(img, "First-pass error rate with Wilson 95% intervals", {20, 34}, 0.7, kInk, 2);
  text(img, "share of items whose final label is reject", {20, 58}, 0.45, kMuted);

  // The axis in hundredths, so the ticks are exact integers whatever the data.
  int upper_pct = 0;
  for (const auto& r : rows)
    if (r.estimate.wilson95.defined)
      upper_pct = std::max(upper_pct, static_cast<int>(std::ceil(r.estimate.wilson95.upper * 100.0 - 1e-9)));
  int axis_pct = std::clamp((upper_pct + 9) / 10 * 10, 10, 100);
  const int step_pct = axis_pct <= 30 ? 5 : 10;
  const auto x_of = [&](double p) { return plot_x + px(static_cast<double>(plot_w) * p * 100.0 / axis_pct); };
  for (int v = 0; v <= axis_pct; v += step_pct) {
    cv::line(img, {x_of(v / 100.0), top - 4}, {x_of(v / 100.0), bottom}, kGrid, 1);
    char buf[16];
    std::snprintf(buf, sizeof buf, "%.2f", v / 100.0);
    text(img, buf, {x_of(v / 100.0), bottom + 20}, 0.42, kMuted, 1, Align::center);
  }
  cv::line(img, {plot_x, bottom}, {plot_x + plot_w, bottom}, kRule, 1);
  text(img, "x/n  rate  [95% interval]", {text_x, top - 10}, 0.42, kMuted);

  for (int i = 0; i < rows_n; ++i) {
    const auto& r = rows[static_cast<std::size_t>(i)];
    const auto& e = r.estimate;
    const int y = top + i * row_h + row_h / 2;
    const bool overall = i == 0;
    const cv::Scalar color = overall ? kOverall : kR1;
    text(img, fit(r.label, 0.5, label_w, overall ? 2 : 1), {20, y + 5}, 0.5, kInk, overall ? 2 : 1);
    const std::string counts = std::to_string(e.successes) + "/" + std::to_string(e.trials);
    if (e.proportion.defined && e.wilson95.defined) {
      const int lo = x_of(e.wilson95.lower), hi = x_of(e.wilson95.upper);
      cv::line(img, {lo, y}, {hi, y}, color, 2, cv::LINE_AA);
      cv::line(img, {lo, y - 6}, {lo, y + 6}, color, 2, cv::LINE_AA);
      cv::line(img, {hi, y - 6}, {hi, y + 6}, color, 2, cv::LINE_AA);
      cv::circle(img, {x_of(e.proportion.value), y}, overall ? 6 : 5, color, cv::FILLED, cv::LINE_AA);
      text(img, counts + "  " + format_statistic(e.proportion) + "  " + format_interval(e.wilson95), {text_x, y + 5},
           0.45, kInk);
    } else {
      const std::string why = e.proportion.defined ? format_interval(e.wilson95) : format_statistic(e.proportion);
      text(img, fit(why, 0.42, plot_w - 10), {plot_x + 6, y + 5}, 0.42, kMuted);
      text(img, counts, {text_x, y + 5}, 0.45, kMuted);
    }
    if (overall && rows_n > 1) cv::line(img, {20, y + row_h / 2}, {W - 20, y + row_h / 2}, kRule, 1);
  }
  char share[16];
  std::snprintf(share, sizeof share, "%.2f", kFpcMinShare);
  text(img, std::string("finite-population correction where n/N >= ") + share, {20, H - 14}, 0.42, kMuted);
  return img;
}

AuditFigurePaths write_audit_figures(const AuditReport& report, const std::filesystem::path& out_dir) {
  AuditFigurePaths p{out_dir / kAgreementTablePng, out_dir / kCategoryAgreementPng, out_dir / kErrorRatePng};
  save_png(agreement_table_figure(report.agreement, report.r1, report.r2), p.agreement_table);
  save_png(category_agreement_figure(report.categories, report.r1, report.r2), p.category_agreement);
  std::vector<RateRow> rates{{"overall", report.overall.estimate}};
  for (const auto& s : report.strata) rates.push_back({s.stratum, s.estimate});
  save_png(error_rate_figure(rates), p.error_rate);
  return p;
}

}  // namespace covlm::audit
