#include "eval/run/charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace covlm::evalrun {
namespace {

constexpr int kWidth = 1100, kHeight = 640;
constexpr int kLeft = 90, kRight = 250, kTop = 70, kBottom = 90;  // plot margins; the legend sits right
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kInk(40, 40, 40), kMuted(120, 120, 120), kGrid(225, 225, 225), kPaper(255, 255, 255);

// Okabe-Ito, as BGR.
const cv::Scalar kPalette[] = {{178, 114, 0}, {0, 159, 230}, {115, 158, 0}, {167, 121, 204},
                               {0, 94, 213},  {66, 228, 240}, {233, 180, 86}, {0, 0, 0}};
cv::Scalar colour(size_t i) { return kPalette[i % (sizeof kPalette / sizeof kPalette[0])]; }

int px(double v) { return static_cast<int>(std::lround(v)); }

int text_width(const std::string& s, double scale, int thickness = 1) {
  int base = 0;
  return cv::getTextSize(s, kFont, scale, thickness, &base).width;
}

void put(cv::Mat& m, const std::string& s, cv::Point at, double scale, const cv::Scalar& c, int thick = 1,
         int align = -1) {  // align: -1 left, 0 centre, 1 right of `at`
  const int w = text_width(s, scale, thick);
  if (align == 0) at.x -= w / 2;
  if (align == 1) at.x -= w;
  cv::putText(m, s, at, kFont, scale, c, thick, cv::LINE_AA);
}

std::string shorten(const std::string& s, double scale, int max_w) {
  if (text_width(s, scale) <= max_w) return s;
  std::string t = s;
  while (t.size() > 1 && text_width(t + "..", scale) > max_w) t.pop_back();
  return t + "..";
}

std::string fmt(const char* f, double v) {
  char b[32];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// A step of 1, 2 or 5 times a power of ten giving at most six ticks up to `top`.
double tick_step(double top) {
  double mag = std::pow(10.0, std::floor(std::log10(std::max(top, 1e-9))));
  for (int i = 0; i < 4; ++i, mag *= 10)
    for (double m : {0.1, 0.2, 0.5})
      if (top / (m * mag) <= 6) return m * mag;
  return top / 5;
}

struct Frame {
  cv::Mat img;
  double y_top = 1;
  int x0 = kLeft, x1 = kWidth - kRight, y0 = kHeight - kBottom, y1 = kTop;  // y0 is the bottom
  int y_of(double v) const { return px(y0 - (y0 - y1) * std::clamp(v / y_top, 0.0, 1.05)); }
};

Frame axes(const ChartText& t, double max_value, std::optional<double> y_max) {
  Frame f;
  f.img = cv::Mat(kHeight, kWidth, CV_8UC3, kPaper);
  double top = y_max ? *y_max : max_value * 1.15;
  if (!(top > 0)) top = 1;
  const double step = tick_step(top);
  if (!y_max) top = std::ceil(top / step) * step;
  f.y_top = top;
  put(f.img, t.title, {kLeft, 40}, 0.8, kInk, 2);
  for (double v = 0; v <= top + 1e-9; v += step) {
    const int y = f.y_of(v);
    cv::line(f.img, {f.x0, y}, {f.x1, y}, kGrid, 1, cv::LINE_AA);
    put(f.img, fmt(step < 1 ? "%.1f" : "%.0f", v), {f.x0 - 8, y + 5}, 0.5, kMuted, 1, 1);
  }
  cv::line(f.img, {f.x0, f.y0}, {f.x1, f.y0}, kInk, 1, cv::LINE_AA);
  cv::line(f.img, {f.x0, f.y0}, {f.x0, f.y1}, kInk, 1, cv::LINE_AA);
  // The y label, rotated: drawn on its own canvas and turned.
  if (!t.y_label.empty()) {
    const int w = text_width(t.y_label, 0.55) + 10;
    cv::Mat label(26, w, CV_8UC3, kPaper);
    put(label, t.y_label, {5, 19}, 0.55, kInk);
    cv::Mat turned;
    cv::rotate(label, turned, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y = std::max(0, (f.y0 + f.y1) / 2 - w / 2);
    if (y + turned.rows <= f.img.rows) turned.copyTo(f.img(cv::Rect(12, y, turned.cols, turned.rows)));
  }
  if (!t.x_label.empty()) put(f.img, t.x_label, {(f.x0 + f.x1) / 2, kHeight - 25}, 0.55, kInk, 1, 0);
  return f;
}

// `s` in lines no wider than max_w: broken at spaces, a word wider than a line broken inside.
// Nothing is dropped: legends name runs, and a cut name made different runs look the same.
std::vector<std::string> wrap(const std::string& s, double scale, int max_w) {
  std::vector<std::string> lines;
  std::string cur;
  auto fits = [&](const std::string& t) { return text_width(t, scale) <= max_w; };
  size_t i = 0;
  while (i < s.size()) {
    size_t j = s.find(' ', i);
    if (j == std::string::npos) j = s.size();
    std::string word = s.substr(i, j - i);
    i = j + 1;
    const std::string joined = cur.empty() ? word : cur + " " + word;
    if (fits(joined)) {
      cur = joined;
      continue;
    }
    if (!cur.empty()) lines.push_back(cur);
    cur.clear();
    while (!word.empty() && !fits(word)) {  // a word longer than a line
      size_t n = word.size();
      while (n > 1 && !fits(word.substr(0, n))) --n;
      lines.push_back(word.substr(0, n));
      word.erase(0, n);
    }
    cur = word;
  }
  if (!cur.empty() || lines.empty()) lines.push_back(cur);
  return lines;
}

void legend(Frame& f, const std::vector<ChartSeries>& series, bool lines) {
  int y = kTop + 10;
  for (size_t i = 0; i < series.size(); ++i, y += 10) {
    const int x = f.x1 + 25;
    if (lines) {
      cv::line(f.img, {x, y - 5}, {x + 26, y - 5}, colour(i), 3, cv::LINE_AA);
      cv::circle(f.img, {x + 13, y - 5}, 4, colour(i), cv::FILLED, cv::LINE_AA);
    } else {
      cv::rectangle(f.img, {x, y - 14}, {x + 20, y + 2}, colour(i), cv::FILLED);
    }
    for (const std::string& l : legend_lines(series[i].name)) {
      put(f.img, l, {x + 34, y}, 0.5, kInk);
      y += 18;
    }
  }
}

double max_of(const std::vector<ChartSeries>& series) {
  double m = 0;
  for (const auto& s : series)
    for (const auto& v : s.values)
      if (v && std::isfinite(*v)) m = std::max(m, *v);
  return m;
}

}  // namespace

std::vector<std::string> legend_lines(const std::string& name) { return wrap(name, 0.5, kRight - 65); }

cv::Mat bar_chart(const ChartText& t, const std::vector<std::string>& categories, const std::vector<ChartSeries>& series,
                  std::optional<double> y_max) {
  Frame f = axes(t, max_of(series), y_max);
  const double group_w = static_cast<double>(f.x1 - f.x0) / static_cast<double>(std::max<size_t>(1, categories.size()));
  const double bar_w = group_w * 0.8 / static_cast<double>(std::max<size_t>(1, series.size()));
  const double value_scale = std::clamp(bar_w / 70.0, 0.35, 0.5);
  for (size_t c = 0; c < categories.size(); ++c) {
    const double g0 = f.x0 + group_w * static_cast<double>(c) + group_w * 0.1;
    put(f.img, shorten(categories[c], 0.55, px(group_w) - 6), {px(g0 + group_w * 0.4), f.y0 + 24}, 0.55, kInk, 1, 0);
    for (size_t s = 0; s < series.size(); ++s) {
      const auto& v = c < series[s].values.size() ? series[s].values[c] : std::nullopt;
      const int bx0 = px(g0 + bar_w * static_cast<double>(s)), bx1 = px(g0 + bar_w * static_cast<double>(s + 1)) - 2;
      if (!v || !std::isfinite(*v)) {
        put(f.img, "n/a", {(bx0 + bx1) / 2, f.y0 - 6}, 0.35, kMuted, 1, 0);
        continue;
      }
      const int y = f.y_of(*v);
      cv::rectangle(f.img, {bx0, y}, {bx1, f.y0 - 1}, colour(s), cv::FILLED);
      put(f.img, fmt(t.value_format.c_str(), *v), {(bx0 + bx1) / 2, y - 6}, value_scale, kInk, 1, 0);
    }
  }
  legend(f, series, false);
  return f.img;
}

cv::Mat line_chart(const ChartText& t, const std::vector<std::string>& x_labels, const std::vector<ChartSeries>& series) {
  Frame f = axes(t, max_of(series), std::nullopt);
  const size_t n = std::max<size_t>(1, x_labels.size());
  const double step = static_cast<double>(f.x1 - f.x0 - 40) / static_cast<double>(std::max<size_t>(1, n - 1));
  auto x_of = [&](size_t i) { return px(f.x0 + 20 + step * static_cast<double>(i)); };
  for (size_t i = 0; i < x_labels.size(); ++i) {
    cv::line(f.img, {x_of(i), f.y0}, {x_of(i), f.y0 + 5}, kInk, 1);
    put(f.img, x_labels[i], {x_of(i), f.y0 + 24}, 0.55, kInk, 1, 0);
  }
  for (size_t s = 0; s < series.size(); ++s) {
    std::optional<cv::Point> prev;
    for (size_t i = 0; i < series[s].values.size() && i < x_labels.size(); ++i) {
      const auto& v = series[s].values[i];
      if (!v || !std::isfinite(*v)) {
        prev.reset();
        continue;
      }
      const cv::Point p(x_of(i), f.y_of(*v));
      if (prev) cv::line(f.img, *prev, p, colour(s), 3, cv::LINE_AA);
      cv::circle(f.img, p, 5, colour(s), cv::FILLED, cv::LINE_AA);
      prev = p;
    }
    if (prev) put(f.img, fmt(t.value_format.c_str(), *series[s].values[std::min(series[s].values.size(), x_labels.size()) - 1]),
                  {prev->x + 8, prev->y + 5}, 0.45, colour(s));
  }
  legend(f, series, true);
  return f.img;
}

void write_png(const cv::Mat& image, const std::filesystem::path& path) {
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), image, {cv::IMWRITE_PNG_COMPRESSION, 6});
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot write the figure: " + e.what());
  }
  if (!ok) throw std::runtime_error(path.string() + ": cannot write the figure");
}

}  // namespace covlm::evalrun
