// Plain bar and line charts for `covlm eval report` (OpenCV drawing): a white canvas, axes with
// ticks, one colour per series (Okabe-Ito, legible in grey and to colour-blind readers), values
// printed on the bars, a legend. Missing values are left out, never drawn as zero.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace covlm::evalrun {

struct ChartSeries {
  std::string name;
  std::vector<std::optional<double>> values;  // one per category / x position
};

struct ChartText {
  std::string title, x_label, y_label;
  std::string value_format = "%.1f";  // printed above bars / beside the last point
};

// Grouped bars: one group per category, one bar per series. The y axis starts at 0 and ends at
// y_max when given, else a round number above the largest value.
cv::Mat bar_chart(const ChartText& text, const std::vector<std::string>& categories,
                  const std::vector<ChartSeries>& series, std::optional<double> y_max = std::nullopt);
// Lines over evenly spaced x positions (labelled), one per series, with point markers.
cv::Mat line_chart(const ChartText& text, const std::vector<std::string>& x_labels,
                   const std::vector<ChartSeries>& series);

// A series' name as the legend writes it: wrapped to the legend's width, never cut.
std::vector<std::string> legend_lines(const std::string& name);

// Throws std::runtime_error naming the file when it cannot be written.
void write_png(const cv::Mat& image, const std::filesystem::path& path);

}  // namespace covlm::evalrun
