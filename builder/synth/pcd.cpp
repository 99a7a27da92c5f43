#include "builder/synth/pcd.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <cstdlib>
#include <sstream>
#include <stdexcept>

namespace covlm::synth {
namespace {

// Byte order is spelled out rather than memcpy'd so the files are little-endian on any host.
void put_float_le(std::string& out, float f) {
  const uint32_t u = std::bit_cast<uint32_t>(f);
  for (int shift = 0; shift < 32; shift += 8) out.push_back(static_cast<char>((u >> shift) & 0xffU));
}

float get_float_le(const char* p) {
  uint32_t u = 0;
  for (int i = 0; i < 4; ++i)
    u |= static_cast<uint32_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return std::bit_cast<float>(u);
}

[[noreturn]] void bad(const std::string& what) { throw std::runtime_error("PCD: " + what); }

std::vector<std::string> words(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> out;
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

long to_count(const std::string& key, const std::string& value) {
  char* end = nullptr;
  const long n = std::strtol(value.c_str(), &end, 10);
  if (end == value.c_str() || *end != '\0' || n < 0) bad(key + " is not a count: '" + value + "'");
  return n;
}

}  // namespace

std::string pcd_bytes(const std::vector<Eigen::Vector4f>& points) {
  const std::string n = std::to_string(points.size());
  std::string out =
      "# .PCD v0.7 - Point Cloud Data file format\n"
      "VERSION .7\n"
      "FIELDS x y z intensity\n"
      "SIZE 4 4 4 4\n"
      "TYPE F F F F\n"
      "COUNT 1 1 1 1\n"
      "WIDTH " + n + "\n"
      "HEIGHT 1\n"
      "VIEWPOINT 0 0 0 1 0 0 0\n"
      "POINTS " + n + "\n"
      "DATA binary\n";
  out.reserve(out.size() + 16 * points.size());
  for (const Eigen::Vector4f& p : points)
    for (int i = 0; i < 4; ++i) put_float_le(out, p[i]);
  return out;
}

std::vector<Eigen::Vector4f> parse_pcd(const std::string& bytes) {
  std::vector<std::string> fields, sizes, types, counts;
  long width = -1, height = -1, points = -1;
  std::string data;
  size_t pos = 0;
  while (data.empty()) {
    if (pos >= bytes.size()) bad("header ends before a DATA line");
    size_t eol = bytes.find('\n', pos);
    if (eol == std::string::npos) eol = bytes.size();
    std::string line = bytes.substr(pos, eol - pos);
    pos = eol + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> w = words(line);
    if (w.empty() || w[0][0] == '#') continue;
    const std::string key = w[0];
    w.erase(w.begin());
    if (key == "VERSION" || key == "VIEWPOINT") continue;
    if (key == "FIELDS") fields = w;
    else if (key == "SIZE") sizes = w;
    else if (key == "TYPE") types = w;
    else if (key == "COUNT") counts = w;
    else if (key == "WIDTH" && w.size() == 1) width = to_count(key, w[0]);
    else if (key == "HEIGHT" && w.size() == 1) height = to_count(key, w[0]);
    else if (key == "POINTS" && w.size() == 1) points = to_count(key, w[0]);
    else if (key == "DATA" && w.size() == 1) data = w[0];
    else bad("unexpected header line '" + line + "'");
  }
  if (fields.empty()) bad("no FIELDS line");
  if (sizes.size() != fields.size() || types.size() != fields.size())
    bad("SIZE and TYPE must list one entry per field");
  if (!counts.empty() && counts.size() != fields.size()) bad("COUNT must list one entry per field");
  for (size_t i = 0; i < fields.size(); ++i) {
    if (sizes[i] != "4" || types[i] != "F" || (!counts.empty() && counts[i] != "1"))
      bad("field '" + fields[i] + "' is not a single float32 (only SIZE 4 TYPE F COUNT 1 is read)");
  }
  if (width < 0 || height < 0) bad("missing WIDTH or HEIGHT");
  if (points < 0) points = width * height;
  if (points != width * height) bad("POINTS differs from WIDTH * HEIGHT");

  // Where x, y, z and intensity sit in a record; intensity may be absent.
  std::array<long, 4> column{-1, -1, -1, -1};
  const std::array<const char*, 4> names{"x", "y", "z", "intensity"};
  for (size_t i = 0; i < fields.size(); ++i)
    for (size_t k = 0; k < 4; ++k)
      if (fields[i] == names[k]) column[k] = static_cast<long>(i);
  if (column[0] < 0 || column[1] < 0 || column[2] < 0) bad("FIELDS lacks x, y or z");

  const size_t n = static_cast<size_t>(points);
  const size_t nf = fields.size();
  std::vector<float> values(n * nf);
  if (data == "binary") {
    if (bytes.size() - std::min(pos, bytes.size()) < n * nf * 4)
      bad("binary body holds fewer than " + std::to_string(n) + " records");
    for (size_t i = 0; i < n * nf; ++i) values[i] = get_float_le(bytes.data() + pos + 4 * i);
  } else if (data == "ascii") {
    std::istringstream in(bytes.substr(std::min(pos, bytes.size())));
    for (size_t i = 0; i < n * nf; ++i) {
      std::string token;
      if (!(in >> token)) bad("ascii body holds fewer than " + std::to_string(n) + " records");
      values[i] = std::strtof(token.c_str(), nullptr);
    }
  } else {
    bad("unsupported DATA encoding '" + data + "' (ascii and binary are read)");
  }

  std::vector<Eigen::Vector4f> out(n, Eigen::Vector4f::Zero());
  for (size_t i = 0; i < n; ++i)
    for (size_t k = 0; k < 4; ++k)
      if (column[k] >= 0) out[i][static_cast<Eigen::Index>(k)] = values[i * nf + static_cast<size_t>(column[k])];
  return out;
}

}  // namespace covlm::synth
