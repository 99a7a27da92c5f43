#include "eval/run/run_files.h"

#include <fstream>
#include <map>
#include <set>
#include <stdexcept>
#include <unistd.h>

#include "covlm/version.h"
#include "db/eval_run_db.h"
#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"

namespace covlm::evalrun {
namespace fs = std::filesystem;
using json = nlohmann::json;

void write_file_atomic(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".partial-" + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f << text;
    f.flush();
    if (!f) throw std::runtime_error(path.string() + ": cannot write");
  }
  fs::rename(tmp, path);
}

namespace {

std::string jsonl(const std::vector<json>& rows) {
  std::string s;
  for (const auto& r : rows) s += r.dump() + "\n";
  return s;
}

template <typename Refs>
void keep_frames(Refs& refs, const RunRecord& r) {
  if (!r.limited) return;  // a full run keeps every reference: every denominator is the release's
  const std::set<std::string> frames(r.frames.begin(), r.frames.end());
  std::erase_if(refs.rows, [&](const auto& x) { return !frames.count(x.sample_id); });
}

void throw_problems(std::vector<eval::InputProblem> a, const std::vector<eval::InputProblem>& b) {
  a.insert(a.end(), b.begin(), b.end());
  if (!a.empty()) throw eval::InputError(std::move(a));
}

json waypoints_json(const eval::Waypoints& w) {
  json a = json::array();
  for (const auto& p : w) a.push_back({p[0], p[1]});
  return a;
}

}  // namespace

void finish_run(const RunRecord& record, db::Connection& run_db, RunReport& rep) {
  std::map<std::pair<std::string, std::string>, db::EvalAnswer> by_pair;
  for (auto& a : db::eval_answers(run_db)) by_pair[{a.sample_id, a.condition}] = std::move(a);
  std::vector<json> answers, predictions;
  std::set<std::string> served;
  const fs::path pred_path = record.out / "predictions.jsonl";
  // The stored answer to this request (another key: an answer to another prompt), listed in
  // answers.jsonl either way.
  rep.answered = 0;
  auto answer_to = [&](const AskedPrompt& q) -> const db::EvalAnswer* {
    const auto it = by_pair.find({q.sample_id, q.condition});
    const db::EvalAnswer* a = it != by_pair.end() && it->second.request_key == q.request_key ? &it->second : nullptr;
    if (a && (a->status == "ok" || a->status == "truncated")) ++rep.answered;
    answers.push_back({{"sample_id", q.sample_id}, {"condition", q.condition}, {"request_key", q.request_key},
                       {"status", a ? a->status : "not_answered"}, {"server_model", a ? a->server_model : ""},
                       {"content", a ? json(a->content) : json()}});
    return a;
  };

  if (record.task == Task::Cdqa) {
    for (const auto& q : record.asked) {
      const db::EvalAnswer* a = answer_to(q);
      if (a && (a->status == "ok" || a->status == "truncated")) {
        served.insert(a->server_model);
        predictions.push_back({{"sample_id", q.sample_id}, {"condition", q.condition}, {"response", a->content}});
      }
    }
    write_file_atomic(record.out / "answers.jsonl", jsonl(answers));
    write_file_atomic(pred_path, jsonl(predictions));
    auto refs = eval::read_cdqa_references(record.release / eval::kCdqaReferencesPath);
    keep_frames(refs, record);
    auto preds = eval::read_cdqa_predictions(pred_path);
    throw_problems(std::move(refs.problems), preds.problems);
    eval::CdqaOptions opt;
    opt.split = record.split;
    opt.references_label = (record.release / eval::kCdqaReferencesPath).string();
    opt.predictions_label = pred_path.string();
    eval::CdqaReport r = eval::score_cdqa(refs.rows, preds.rows, opt);
    r.ignored_answer_fields = preds.ignored_answer_fields;
    rep.scores = eval::to_json(r);
    rep.markdown = eval::format_cdqa_markdown(r);
  } else {
    const fs::path ref_path = eval::cp_references_in(record.release);
    auto refs = eval::read_cp_references(ref_path);
    keep_frames(refs, record);
    std::map<std::string, const eval::CpReference*> ref_of;
    for (const auto& r : refs.rows) ref_of[r.sample_id] = &r;
    for (const auto& q : record.asked) {
      const db::EvalAnswer* a = answer_to(q);
      if (!a || (a->status != "ok" && a->status != "truncated")) continue;  // missing: scored as unparseable
      served.insert(a->server_model);
      // The public structured row. A part that does not parse is written as the public code
      // writes an unknown (UNKNOWN, no waypoints), so the file scores as the raw text does.
      const eval::ParsedPlan p = eval::parse_plan_text(a->content);
      json row = {{"sample_id", q.sample_id}, {"token", q.token}, {"split", q.split}, {"condition", q.condition},
                  {"pred_command", p.parsed ? std::string(eval::command_class_name(p.command)) : "UNKNOWN"},
                  {"pred_waypoints", p.parsed ? waypoints_json(p.waypoints) : json()}};
      if (const auto r = ref_of.find(q.sample_id); r != ref_of.end()) {
        row["gt_command"] = std::string(eval::command_class_name(r->second->command));
        row["gt_waypoints"] = waypoints_json(r->second->waypoints);
      }
      predictions.push_back(std::move(row));
    }
    write_file_atomic(record.out / "answers.jsonl", jsonl(answers));
    write_file_atomic(pred_path, jsonl(predictions));
    auto preds = eval::read_cp_predictions(pred_path);
    throw_problems(std::move(refs.problems), preds.problems);
    eval::CpOptions opt;
    opt.split = record.split;
    opt.references_label = ref_path.string();
    opt.predictions_label = pred_path.string();
    const eval::CpReport r = eval::score_cp(refs.rows, preds.rows, opt);
    rep.scores = eval::to_json(r);
    rep.markdown = eval::format_cp_markdown(r);
  }
  rep.served_models.assign(served.begin(), served.end());
  const std::string head = "Model " + record.model +
                           (rep.served_models.empty() ? "" : " (served as " + rep.served_models.front() + ")") +
                           ", release manifest " + record.manifest_sha256.substr(0, 16) +
                           (record.limited ? ", " + std::to_string(record.frames.size()) + " frames (--limit)" : "") +
                           (record.image_budget > 0 ? ", images at " + std::to_string(record.image_budget) + " pixels" : "") +
                           (record.modified_files.empty() ? "" : ", MODIFIED release files") +
                           (rep.answered < static_cast<int64_t>(record.asked.size())
                                ? ", INCOMPLETE: " + std::to_string(rep.answered) + " of " +
                                      std::to_string(record.asked.size()) + " requests answered"
                                : "") +
                           ", covlm " + kToolkitVersion + ".\n\n";
  rep.markdown = head + rep.markdown;
  write_file_atomic(record.out / "scores.json",
                    json{{"run", (record.out / "run.json").filename().string()}, {"task", task_name(record.task)},
                         {"model", record.model}, {"served_models", rep.served_models}, {"report", rep.scores}}
                            .dump(1) + "\n");
  write_file_atomic(record.out / "scores.md", rep.markdown);
}

void write_run_json(const RunRecord& r, const RunReport& rep) {
  json counts = {{"requests", rep.requests},      {"stored_before", rep.stored},     {"sent", rep.sent},
                 {"failed", rep.failed},          {"not_started", rep.not_started},  {"image_encodings", rep.image_encodings},
                 {"images_sent_as_is", rep.images_sent_as_is},
                 {"source_images", rep.source_images}, {"seconds", rep.seconds}, {"asking_seconds", rep.asking_seconds}};
  const json j = {
      {"format", kRunFormat},
      {"task", task_name(r.task)},
      {"toolkit_version", kToolkitVersion},
      {"model", {{"asked", r.model}, {"served", rep.served_models}}},
      {"release",
       {{"path", fs::absolute(r.release).lexically_normal().string()},
        {"manifest_sha256", r.manifest_sha256},
        {"toolkit_version", r.release_toolkit},
        {"prompts_file", fs::relative(r.prompts_file, r.release).string()},
        {"modified_files", r.modified_files}}},
      {"decoding", r.decoding},
      {"image_pixel_budget", r.image_budget > 0 ? json(r.image_budget) : json("the prompts' image_pixel_budget")},
      {"answered", {{"requests", r.asked.size()}, {"answered", rep.answered}}},
      {"request_params", r.params},
      {"split", r.split},
      {"frames", r.frames.size()},
      {"limited", r.limited},
      {"last_invocation", counts},
      {"gave_up", rep.gave_up},
  };
  write_file_atomic(r.out / "run.json", j.dump(1) + "\n");
}

RunSummary read_run(const fs::path& dir) {
  auto read = [&](const char* name) {
    const fs::path p = dir / name;
    std::ifstream in(p, std::ios::binary);
    if (!in) throw std::runtime_error(p.string() + ": cannot read (is " + dir.string() + " a finished covlm eval run?)");
    const json j = json::parse(in, nullptr, false);
    if (!j.is_object()) throw std::runtime_error(p.string() + ": expected a JSON object");
    return j;
  };
  RunSummary s;
  s.dir = dir;
  s.run = read("run.json");
  if (s.run.value("format", "") != kRunFormat)
    throw std::runtime_error((dir / "run.json").string() + ": field 'format': expected \"" + kRunFormat + "\"");
  const json scores = read("scores.json");
  s.task = s.run.value("task", "");
  if (s.task != "cdqa" && s.task != "cp")
    throw std::runtime_error((dir / "run.json").string() + ": field 'task': expected cdqa or cp");
  if (!scores.contains("report") || !scores["report"].is_object())
    throw std::runtime_error((dir / "scores.json").string() + ": field 'report': expected the evaluator's report");
  s.scores = scores["report"];
  s.model = s.run["model"].value("asked", "");
  const json served = s.run["model"].value("served", json::array());
  const json answered = s.run.value("answered", json::object());
  s.asked = answered.value("requests", int64_t{0});
  s.answered = answered.value("answered", s.asked);
  s.label = !served.empty() && served[0].is_string() && !served[0].get<std::string>().empty() ? served[0].get<std::string>()
                                                                                              : s.model;
  return s;
}

}  // namespace covlm::evalrun
