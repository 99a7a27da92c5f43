// The loopback model of `covlm eval run`'s tests and bench_eval: a model that answers every
// question of a release right. It knows each CDQA prompt's sample by its text (rendered as the
// run renders it) and each CP prompt's sample by its ego image (encoded as the run encodes it),
// and answers with the release's references.
#pragma once

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/util/sha256.h"
#include "builder/vlm/image_encoding.h"
#include "builder/vlm/jpeg_pass_through.h"
#include "eval/run/cdqa_prompt.h"

namespace covlm::testing {

class EvalOracle {
 public:
  EvalOracle(const std::filesystem::path& release, const std::filesystem::path& spd_root) {
    using nlohmann::json;
    for (const json& b : rows(release / "cdqa_eval/prompts.jsonl")) {
      ++cdqa_rows;
      const std::string text = evalrun::cdqa_prompt_text(b, "oracle");
      const auto [it, fresh] = cdqa_sample_of_text_.emplace(text, b["sample_id"]);
      if (!fresh && it->second != b["sample_id"]) throw std::runtime_error("two samples render the same prompt");
    }
    for (const json& r : rows(release / "cdqa_eval/references.jsonl"))
      cdqa_answers_[r["sample_id"]][r["task"].get<std::string>()] = r["answer"].is_null() ? json("N/A") : r["answer"];
    for (const json& r : rows(release / "cp_eval/references.jsonl"))
      cp_answer_[r["sample_id"]] = {{"command", r["command"]}, {"waypoints", r["waypoints"]}};
    const json manifest = json::parse(std::ifstream(release / "manifest.json"));
    const std::string prefix = manifest["options"].value("dataset_prefix", "data/V2X-Seq-SPD/");
    for (const json& p : rows(release / "cp_eval/prompts.jsonl")) {
      ++cp_rows;
      const std::string ego = p["ego_image"].get<std::string>().substr(prefix.size());
      // As the run sends it: its own bytes when it already fits, else encoded.
      const std::string bytes = read_file_bytes(spd_root / ego);
      const auto same = vlm::pass_through_jpeg(bytes, p["image_pixel_budget"]);
      cp_sample_of_ego_[same ? same->jpeg_sha256 : vlm::encode_image_bytes(bytes, p["image_pixel_budget"]).jpeg_sha256] =
          p["sample_id"];
    }
  }

  // `text`: the request's text parts (a trailing newline is ignored); `images`: the SHA-256 of
  // each image's bytes, in order.
  std::string answer(std::string text, const std::vector<std::string>& images) const {
    return answer(std::move(text), [&]() -> std::optional<std::string> {
      return images.empty() ? std::nullopt : std::optional<std::string>(images[0]);
    });
  }
  // The same, asking for the first image's SHA-256 only when the text is not a CDQA prompt's:
  // a server that skips hashing the images it does not need leaves the cores to the client.
  std::string answer(std::string text, const std::function<std::optional<std::string>()>& first_image_sha) const {
    if (!text.empty() && text.back() == '\n') text.pop_back();
    if (const auto t = cdqa_sample_of_text_.find(text); t != cdqa_sample_of_text_.end())
      return "```json\n" + cdqa_answers_.at(t->second).dump() + "\n```";
    if (const auto sha = first_image_sha())
      if (const auto e = cp_sample_of_ego_.find(*sha); e != cp_sample_of_ego_.end())
        return cp_answer_.at(e->second).dump();
    return "unknown prompt";
  }

  size_t cdqa_rows = 0, cp_rows = 0;

 private:
  static std::vector<nlohmann::json> rows(const std::filesystem::path& p) {
    std::vector<nlohmann::json> out;
    std::ifstream in(p);
    if (!in) throw std::runtime_error(p.string() + ": cannot read");
    for (std::string line; std::getline(in, line);)
      if (!line.empty()) out.push_back(nlohmann::json::parse(line));
    return out;
  }

  std::map<std::string, std::string> cdqa_sample_of_text_, cp_sample_of_ego_;
  std::map<std::string, nlohmann::json> cdqa_answers_, cp_answer_;
};

}  // namespace covlm::testing
