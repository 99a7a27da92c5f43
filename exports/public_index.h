// The release's index.jsonl as the public CoVLM-Bench index builder writes it from our L4 folder
// (`projects/covla_baseline/data/build_index.py --target-parts 3`), and the public three-part
// parser's verdict on its target_text (`projects/covla_baseline/three_part_cot.py`). Both are
// re-stated here from their documented behaviour (../shared/spec/covlm-bench-formats.md), so
// that a user who rebuilds the index from our l4_cot folder gets our file byte for byte.
//
// What the builder does, field by field, for one L4 file (rows in file-name order):
//   sample_id   the file stem          token, split   the file's, else from the stem
//   scene_token, ego_image, infra_image, l3_path (input_bundle.l3_path), command
//               (gt_action.command), horizon_sec (gt_action.horizon_sec, else 3.0),
//               critical_object_ids, infra_only_critical_ids: the file's values
//   l4_path     str(Path(--l4-dir) / file name)
//   waypoints   gt_action.waypoints, each coordinate as a Python float
//   target_text "Part 1 - Scene overview:\n" + strip(scene_overview) + "\n\n" +
//               "Part 2 - V2X-aware critical objects:\n" + strip(critical_objects_v2x) + "\n\n" +
//               "Part 3 - Decision reasoning:\n" + strip(decision_reasoning), stripped, + "\n"
// and it skips a file without ego_image, infra_image, six waypoints or a command other than
// UNKNOWN. Each row is json.dumps(row, ensure_ascii=False) + "\n": keys in the order above,
// ", " and ": " separators, floats as Python's repr, non-ASCII text unescaped.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace covlm::exports {

// Python's str.strip(): removes the code points str.isspace() accepts (ASCII whitespace,
// U+001C..U+001F, U+0085, U+00A0, U+1680, U+2000..U+200A, U+2028, U+2029, U+202F, U+205F,
// U+3000) from both ends of UTF-8 text.
std::string python_strip(std::string_view s);

// float.__repr__: the shortest digits that read back as `v`, in fixed notation when the decimal
// exponent is in [-4, 16) ("0.0001", "3.0", "1000000000000000.0"), else "1e-05", "1.5e+16";
// "NaN", "Infinity", "-Infinity" as json.dumps writes them.
std::string python_float_repr(double v);

// json.dumps(v, ensure_ascii=False) for a value made of objects (keys in their stored order),
// arrays, strings, booleans, null, integers and floats.
std::string python_json_dumps(const nlohmann::ordered_json& v);

// Path(dir) / name as Python prints it: empty and "." components dropped, repeated slashes one.
std::string python_path_join(std::string_view dir, std::string_view name);

// format_l4_target(..., target_parts=3).
std::string public_target_text(std::string_view scene_overview, std::string_view critical_objects_v2x,
                               std::string_view decision_reasoning);

// The error names parse_three_part_cot() would give `text` (unexpected_preamble,
// expected_exactly_one_ordered_part_1_2_3_sequence, unexpected_or_duplicate_part_header,
// unexpected_part_N_label, empty_scene_understanding / empty_critical_evidence /
// empty_decision_reasoning, forbidden_part4_header / forbidden_action_field /
// forbidden_command_field / forbidden_waypoint_field), in its order; empty when it accepts it.
// Letters match ASCII case-insensitively and whitespace is Python's; the Unicode case and digit
// equivalences of Python's regular expressions are not modelled.
std::vector<std::string> three_part_problems(std::string_view text);

struct PublicIndexRow {
  nlohmann::ordered_json row;        // the builder's row (meaningful when `missing` is empty)
  std::vector<std::string> missing;  // the builder's skip reasons: ego_image, infra_image,
                                     // 6-step waypoints, command
};

// The row the builder writes for the L4 file `sample_id`.json holding `l4`, found under the
// folder `l4_dir` as the builder is given it (e.g. "data/covlm_bench/l4_cot_v1"). Only the
// shapes covlm writes are read: waypoints other than six [x, y] pairs count as missing (the
// builder would resample them), and a missing image is missing (the builder would look for
// one on disk).
PublicIndexRow public_index_row(const std::string& sample_id, const nlohmann::json& l4, std::string_view l4_dir);

}  // namespace covlm::exports
