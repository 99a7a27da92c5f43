#include "exports/evidence_figure.h"

#include <algorithm>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace covlm::exports {
namespace {

// The paper's colours: both green, ego-only blue, roadside-only orange (BGR).
const cv::Scalar kBoth(74, 175, 77), kEgo(184, 126, 55), kInfra(0, 127, 255), kInk(40, 40, 40), kGrid(225, 225, 225);

void text(cv::Mat& m, const std::string& s, cv::Point p, double scale = 0.45, const cv::Scalar& c = kInk, int w = 1) {
  cv::putText(m, s, p, cv::FONT_HERSHEY_SIMPLEX, scale, c, w, cv::LINE_AA);
}

}  // namespace

std::string evidence_figure_png(const EvidenceCounts& counts) {
  const int W = 1200, H = 480;
  cv::Mat m(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  text(m, "Source assignment per class", {30, 30}, 0.6, kInk, 2);
  text(m, "Roadside-only objects per frame", {660, 30}, 0.6, kInk, 2);

  // Left: horizontal stacked bars, one per class, as shares of the class's matched objects.
  std::vector<std::pair<std::string, std::map<std::string, long long>>> rows(counts.by_class.begin(), counts.by_class.end());
  const int x0 = 150, x1 = 560, top = 60, row_h = std::max(18, std::min(34, 360 / std::max<int>(1, static_cast<int>(rows.size()))));
  for (int k = 0; k <= 4; ++k) {
    const int x = x0 + (x1 - x0) * k / 4;
    cv::line(m, {x, top - 5}, {x, top + row_h * static_cast<int>(rows.size())}, kGrid, 1);
    text(m, std::to_string(25 * k) + "%", {x - 12, top + row_h * static_cast<int>(rows.size()) + 18}, 0.4);
  }
  for (size_t i = 0; i < rows.size(); ++i) {
    const auto& src = rows[i].second;
    auto get = [&](const char* k) { auto it = src.find(k); return it == src.end() ? 0LL : it->second; };
    const long long b = get("both"), e = get("ego_only"), r = get("infra_only"), total = b + e + r;
    const int y = top + static_cast<int>(i) * row_h;
    text(m, rows[i].first, {20, y + row_h / 2 + 5});
    if (total == 0) continue;
    int x = x0;
    for (const auto& [n, colour] : {std::pair{b, kBoth}, std::pair{e, kEgo}, std::pair{r, kInfra}}) {
      const int w = static_cast<int>((x1 - x0) * n / total);
      cv::rectangle(m, {x, y + 3}, {x + w, y + row_h - 3}, colour, cv::FILLED);
      x += w;
    }
    text(m, std::to_string(total), {x1 + 8, y + row_h / 2 + 5}, 0.4);
  }
  const int ly = H - 30;
  int lx = 30;
  for (const auto& [name, colour] : {std::pair{"both", kBoth}, std::pair{"ego-only", kEgo}, std::pair{"roadside-only", kInfra}}) {
    cv::rectangle(m, {lx, ly - 10}, {lx + 14, ly + 2}, colour, cv::FILLED);
    text(m, name, {lx + 20, ly});
    lx += 150;
  }

  // Right: histogram of frames by their number of roadside-only objects.
  const int hx0 = 690, hx1 = 1170, hy0 = 60, hy1 = 400;
  long long peak = 1;
  int max_k = 0;
  for (const auto& [k, n] : counts.roadside_only_per_frame) {
    peak = std::max(peak, n);
    max_k = std::max(max_k, k);
  }
  const int bins = max_k + 1;
  const double bw = static_cast<double>(hx1 - hx0) / bins;
  cv::line(m, {hx0, hy1}, {hx1, hy1}, kInk, 1);
  for (const auto& [k, n] : counts.roadside_only_per_frame) {
    const int x = hx0 + static_cast<int>(k * bw);
    const int h = static_cast<int>((hy1 - hy0) * n / peak);
    cv::rectangle(m, {x + 1, hy1 - h}, {x + std::max(2, static_cast<int>(bw)) - 1, hy1}, kInfra, cv::FILLED);
  }
  for (int k = 0; k <= max_k; k += std::max(1, bins / 8)) text(m, std::to_string(k), {hx0 + static_cast<int>((k + 0.3) * bw), hy1 + 18}, 0.4);
  text(m, "frames (max " + std::to_string(peak) + ")", {hx0, hy0 - 8}, 0.4);
  text(m, "roadside-only objects in the frame", {hx0 + 120, hy1 + 40}, 0.45);

  std::vector<uchar> png;
  if (!cv::imencode(".png", m, png)) throw std::runtime_error("evidence figure: PNG encoding failed");
  return {png.begin(), png.end()};
}

}  // namespace covlm::exports
