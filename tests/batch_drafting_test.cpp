// Drafting through batch files: export-batch, an engine played by a test helper (the loopback
// model's answers; some wrong, some cut at max_tokens, some errors), import-batch, further
// rounds with the re-asks, until nothing is left; the database then equals an online run
// against the loopback server giving the same answers.
#include "builder/drafts/batch.h"
#include "builder/drafts/batch_hooks.h"
#include "builder/drafts/encoded_image_store.h"
#include "db/drafts_db.h"
#include "db/request_cache.h"
#include "tests/model_server.h"

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <map>
#include <set>

namespace covlm {
namespace {
using namespace covlm::testing;

// How the model misbehaves, decided by the request body's hash the first time a body is seen,
// so the server and the batch helper misbehave on the same requests: errors (HTTP 400, or the
// error-file shape in batch), an answer cut at max_tokens, text that is not JSON. A body seen
// again is answered well (the loopback model still gets rule-computed answers wrong at first,
// and corrects itself when the re-ask quotes the records).
enum class Fault { None, Http400, BatchError, Cut, NotJson };

class Model {
 public:
  Fault fault(const std::string& body_sha256) {
    std::lock_guard<std::mutex> l(m_);
    if (!seen_.insert(body_sha256).second) return Fault::None;
    switch (body_sha256[0]) {
      case '0': return Fault::Http400;
      case '1': return Fault::BatchError;
      case '2': return Fault::Cut;
      case '3': return Fault::NotJson;
      default: return Fault::None;
    }
  }

 private:
  std::mutex m_;
  std::set<std::string> seen_;
};

std::string completion_body(const std::string& content, const std::string& finish) {
  return json{{"id", "x"},
              {"object", "chat.completion"},
              {"model", "served-qwen3-vl"},
              {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", content}}}, {"finish_reason", finish}}}},
              {"usage", {{"prompt_tokens", 900}, {"completion_tokens", 60}}}}
      .dump();
}

const char* kErrorBody = R"({"error":{"message":"prompt too long for the context","type":"invalid_request_error"}})";

ModelServer::Script online_script(Model& model) {
  return [&model](const Seen& s) {
    Reply r;
    switch (model.fault(s.body_sha256)) {
      case Fault::Http400:
      case Fault::BatchError:  // no such thing online: the server's error
        r.status = 400;
        r.body = kErrorBody;
        break;
      case Fault::Cut: r.body = completion_body(R"({"answer": "cut off mid)", "length"); break;
      case Fault::NotJson: r.body = completion_body("Sure! Here is the answer you asked for.", "stop"); break;
      case Fault::None: r.body = completion_body(good_content(s), "stop"); break;
    }
    return r;
  };
}

// The engine: reads a request file, answers each line as the server would, writes the output
// file. Checks on the way that each line is an OpenAI batch request whose body is the bytes the
// manifest hashed.
int64_t run_engine(const fs::path& requests, const fs::path& output, Model& model, const json& manifest) {
  std::map<std::string, std::string> body_sha;
  for (const auto& r : manifest["requests"]) body_sha[r["custom_id"]] = r["body_sha256"];
  std::ifstream in(requests);
  std::ofstream out(output);
  int64_t n = 0;
  for (std::string line; std::getline(in, line);) {
    ++n;
    const json j = json::parse(line);
    EXPECT_EQ(j["method"], "POST");
    EXPECT_EQ(j["url"], "/v1/chat/completions");
    const std::string id = j["custom_id"];
    // What hosted batch APIs accept.
    EXPECT_TRUE(std::regex_match(id, std::regex("^[A-Za-z0-9_-]{1,64}$"))) << id;
    const std::string head = "\"body\":";
    const size_t at = line.find(head);
    const std::string body = line.substr(at + head.size(), line.size() - at - head.size() - 1);
    EXPECT_EQ(json::parse(body), j["body"]);
    const std::string sha = sha256_hex(body);
    EXPECT_EQ(body_sha[id], sha) << id;
    Seen s;
    s.schema = j["body"]["response_format"]["json_schema"].value("name", "");
    for (const auto& p : j["body"]["messages"][0]["content"])
      if (p.value("type", "") == "text") s.text += p.value("text", "") + "\n";
    json o = {{"id", "batch_req_" + std::to_string(n)}, {"custom_id", id}, {"error", nullptr}};
    auto answer = [&](int status, const std::string& b) {
      o["response"] = {{"status_code", status}, {"request_id", "req_" + std::to_string(n)}, {"body", json::parse(b)}};
    };
    switch (model.fault(sha)) {
      case Fault::Http400: answer(400, kErrorBody); break;
      case Fault::BatchError:
        o["response"] = nullptr;
        o["error"] = {{"code", "batch_expired"}, {"message", "This request could not be executed before the completion window expired."}};
        break;
      case Fault::Cut: answer(200, completion_body(R"({"answer": "cut off mid)", "length")); break;
      case Fault::NotJson: answer(200, completion_body("Sure! Here is the answer you asked for.", "stop")); break;
      case Fault::None: answer(200, completion_body(good_content(s), "stop")); break;
    }
    out << o.dump() << "\n";
  }
  return n;
}

std::string line_of(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);
  return line;
}

// The tables drafting writes, without timestamps and row ids.
std::vector<std::string> snapshot(const fs::path& dbp) {
  db::WorkDb w(dbp);
  std::vector<std::string> rows;
  const char* queries[] = {
      "SELECT item_id, layer, sample_id, template_id, position FROM items ORDER BY item_id",
      "SELECT item_id, version_no, origin, content, draft_status, attempts, drafter, model, server_model, params, "
      "prompt_sha256, prompts_version, image_hashes, request_key, author, note FROM item_versions ORDER BY item_id, version_no",
      "SELECT v.item_id, v.version_no, c.check_name, c.passed, c.messages FROM check_results c JOIN item_versions v "
      "USING(version_id) ORDER BY v.item_id, v.version_no, c.check_name",
      "SELECT item_id, attempt, request_key, status, failures FROM draft_attempts ORDER BY item_id, attempt",
      "SELECT request_key, model, server_model, params, prompt_sha256, image_hashes, status, http_code, content, "
      "raw_response, attempts, prompt_tokens, completion_tokens FROM request_cache ORDER BY request_key",
  };
  for (const char* q : queries) {
    db::Statement st(w.conn(), q);
    while (st.step()) {
      std::string row = std::string(q).substr(7, 20) + ":";
      for (int c = 0; c < st.column_count(); ++c) row += "|" + st.text(c);
      rows.push_back(row);
    }
  }
  return rows;
}

DraftOptions batch_options(const fs::path& dbp) {
  DraftOptions d;
  d.spd_root = tree_root();
  d.work_db = dbp;
  d.drafter = "http";
  d.client.model = "Qwen/Qwen3-VL-32B-Instruct";
  d.image_pixel_budget = 128 * 1024;
  d.log = nullptr;
  return d;
}

void expect_same(const std::vector<std::string>& a, const std::vector<std::string>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a[i], b[i]) << "row " << i;
}

TEST(BatchDrafting, RoundTripEndsInTheDatabaseOfTheOnlineRun) {
  // Online: the loopback server, rerun until every item has a draft (an error leaves its item
  // for a rerun, as it leaves it for the next batch round).
  const fs::path online_db = rule_db("batch-online");
  {
    Model model;
    ModelServer server(online_script(model));
    DraftOptions d = http_options(online_db, server);
    d.client.max_in_flight = 4;
    for (int run = 0; run < 8; ++run) {
      const DraftReport r = run_drafts(d);
      if (r.no_draft + r.blocked == 0) break;
    }
  }

  const fs::path dbp = rule_db("batch-rounds");
  const fs::path dir = testing::temp_dir("batch-rounds-files");
  Model model;
  int rounds = 0;
  int64_t errors = 0, reasks = 0;
  std::vector<fs::path> outputs;
  for (; rounds < 10; ++rounds) {
    drafts::BatchExportOptions e;
    e.drafts = rounds == 0 ? batch_options(dbp) : drafts::recorded_batch_options(dbp);
    e.drafts.log = nullptr;
    e.out_dir = dir / ("round" + std::to_string(rounds));
    e.shard_size = 7;
    const drafts::BatchExportReport x = drafts::export_batch(e);
    std::ifstream mf(x.manifest);
    const json manifest = json::parse(mf);
    EXPECT_EQ(manifest["format"], drafts::kBatchFormat);
    EXPECT_EQ(manifest["counts"]["requests"], x.requests);
    ASSERT_EQ(manifest["requests"].size(), static_cast<size_t>(x.requests));
    if (x.requests == 0) break;
    // The first round encodes the images; the later ones read them from the cache.
    if (rounds == 0) EXPECT_EQ(x.images_from_store, 0);
    else EXPECT_GT(x.images_from_store, 0);
    EXPECT_EQ(x.images_rewritten, 0);
    if (rounds == 0) {
      EXPECT_GT(x.l2, 0);
      EXPECT_EQ(x.l3 + x.l4, 0) << "L3 and L4 wait for their frame's L2";
      EXPECT_GT(x.shards.size(), 1u);
    }
    int64_t lines = 0;
    const fs::path out_dir = dir / ("output" + std::to_string(rounds));
    fs::create_directories(out_dir);
    for (const auto& s : x.shards) {
      EXPECT_LE(s.requests, 7);
      EXPECT_EQ(sha256_file_hex(e.out_dir / s.file), s.sha256);
      lines += run_engine(e.out_dir / s.file, out_dir / ("output-" + s.file), model, manifest);
    }
    EXPECT_EQ(lines, x.requests);
    // The round's folder may go once its files are sent: the answers match through the copy of
    // its manifest kept beside the work database.
    if (rounds % 2 == 1) fs::remove_all(e.out_dir);
    {
      // A frame's lines are adjacent (its requests share the prefix of its two images).
      std::set<std::string> done;
      std::string current;
      db::WorkDb w(dbp);
      std::map<std::string, std::string> sample_of;
      for (const auto& it : db::items(w.conn())) sample_of[it.item_id] = it.sample_id;
      for (const auto& q : manifest["requests"]) {
        const std::string sample = sample_of.at(q["item_id"].get<std::string>());
        if (sample == current) continue;
        EXPECT_TRUE(done.insert(sample).second) << sample << ": its lines are not adjacent";
        current = sample;
      }
    }
    if (rounds == 0) {
      // A duplicate, an unknown id, a cut last line: reported, the rest accepted.
      std::ifstream first(out_dir / ("output-" + x.shards[0].file));
      std::string line;
      std::getline(first, line);
      std::ofstream extra(out_dir / "output-zz-extra.jsonl");
      extra << line << "\n";
      json unknown = json::parse(line);
      unknown["custom_id"] = "no-such-item.L2#1#0000";
      extra << unknown.dump() << "\n";
      extra << line.substr(0, line.size() / 2);
    }
    drafts::BatchImportOptions im;
    im.work_db = dbp;
    im.inputs = {out_dir};
    im.log = nullptr;
    const drafts::BatchImportReport r = drafts::import_batch(im);
    EXPECT_EQ(r.imported, x.requests);
    errors += r.answer_errors;
    reasks += r.drafts.reasks;
    if (rounds == 0) {
      EXPECT_EQ(r.duplicates, 1);
      EXPECT_EQ(r.unknown, 1);
      EXPECT_EQ(r.malformed, 1);
      EXPECT_EQ(r.problems.size(), 3u);
      // Idempotent: the same files again change nothing.
      const auto before = snapshot(dbp);
      const drafts::BatchImportReport again = drafts::import_batch(im);
      EXPECT_EQ(again.imported, again.answer_errors) << "only the error lines are asked for again";
      EXPECT_EQ(again.already_imported + again.imported, x.requests);
      EXPECT_EQ(again.drafts.drafted, 0);
      expect_same(before, snapshot(dbp));
    }
    outputs.push_back(out_dir);
  }
  EXPECT_GE(rounds, 3) << "L2, then L3/L4 with the L2 re-asks, then their re-asks";
  EXPECT_LT(rounds, 10);
  std::printf("batch rounds: %d, error lines %lld, re-asks %lld\n", rounds, static_cast<long long>(errors), static_cast<long long>(reasks));
  EXPECT_GT(errors, 0);
  EXPECT_GT(reasks, 0);

  // Every item has its draft; the database is the online run's.
  {
    db::WorkDb w(dbp);
    EXPECT_TRUE(db::undrafted_item_ids(w.conn(), "L2").empty());
    EXPECT_TRUE(db::undrafted_item_ids(w.conn(), "L3").empty());
    EXPECT_TRUE(db::undrafted_item_ids(w.conn(), "L4").empty());
  }
  const auto online = snapshot(online_db), batch = snapshot(dbp);
  EXPECT_GT(online.size(), 500u);
  expect_same(online, batch);

  // Every output file of every round at once, in order: all already imported, nothing changes.
  drafts::BatchImportOptions all;
  all.work_db = dbp;
  all.inputs = outputs;
  all.log = nullptr;
  const drafts::BatchImportReport r = drafts::import_batch(all);
  EXPECT_EQ(r.imported, 0);
  EXPECT_GT(r.already_imported, 0);
  expect_same(batch, snapshot(dbp));
}

// Output files of an export made before custom_ids were hashed (item#attempt#key#body_sha256)
// still import; a hashed id no recorded manifest lists is reported, not guessed.
TEST(BatchDrafting, OlderCustomIdsStillImportAndUnknownHashedIdsAreReported) {
  const fs::path dbp = rule_db("batch-old-ids");
  const fs::path dir = testing::temp_dir("batch-old-ids-files");
  drafts::BatchExportOptions e;
  e.drafts = batch_options(dbp);
  e.drafts.layers = {covlm::Layer::L2};
  e.drafts.limit = 4;
  e.out_dir = dir / "round0";
  const auto x = drafts::export_batch(e);
  ASSERT_EQ(x.requests, 4);
  const json manifest = json::parse(std::ifstream(x.manifest));
  Model model;
  fs::create_directories(dir / "out");
  run_engine(e.out_dir / x.shards[0].file, dir / "out" / "new.jsonl", model, manifest);
  // The same answers under the older ids, written by the manifest's fields.
  std::map<std::string, std::string> older;
  for (const auto& q : manifest["requests"])
    older[q["custom_id"]] = drafts::batch_match_id(q["item_id"], q["attempt"], q["request_key"]) + "#" +
                            q["body_sha256"].get<std::string>();
  {
    std::ifstream in(dir / "out" / "new.jsonl");
    std::ofstream out(dir / "old.jsonl");
    for (std::string line; std::getline(in, line);) {
      json j = json::parse(line);
      j["custom_id"] = older.at(j["custom_id"]);
      out << j.dump() << "\n";
    }
    json stale = json::parse(line_of(dir / "out" / "new.jsonl"));
    stale["custom_id"] = "covlm-000000000000000000000000000000000000000000000000";
    out << stale.dump() << "\n";
  }
  drafts::BatchImportOptions im;
  im.work_db = dbp;
  im.inputs = {dir / "old.jsonl"};
  im.log = nullptr;
  const auto r = drafts::import_batch(im);
  EXPECT_EQ(r.imported, 4);
  EXPECT_EQ(r.unknown, 1);
  ASSERT_EQ(r.problems.size(), 1u);
  EXPECT_NE(r.problems[0].find("old.jsonl:5: custom_id 'covlm-0000"), std::string::npos) << r.problems[0];
  EXPECT_NE(r.problems[0].find("no export manifest"), std::string::npos) << r.problems[0];
  // The new ids of the same answers: already imported.
  im.inputs = {dir / "out"};
  const auto again = drafts::import_batch(im);
  EXPECT_EQ(again.imported, again.answer_errors);
  EXPECT_EQ(again.already_imported + again.imported, 4);
  EXPECT_EQ(again.unknown, 0);
}

// The encoded-image cache: a second round reads what the first encoded, byte for byte; a file
// cut short or from another encoder version is ignored, named once, and rewritten.
TEST(BatchDrafting, EncodedImageCacheIsReusedAndABadFileIsRewritten) {
  const fs::path dir = testing::temp_dir("encoded-image-store");
  fs::path source;
  for (const auto& e : fs::recursive_directory_iterator(tree_root()))
    if (e.path().extension() == ".jpg") {
      source = e.path();
      break;
    }
  ASSERT_FALSE(source.empty());
  char* text = nullptr;
  size_t size = 0;
  FILE* log = open_memstream(&text, &size);
  drafts::EncodedImageStore store(dir / "work.db.encoded-images", log);
  vlm::ImageCache::Image first;
  {
    vlm::ImageCache cache;
    cache.set_store(&store);
    first = cache.get_file(source, 64 * 1024);
    EXPECT_EQ(cache.encode_count(), 1u);
    EXPECT_EQ(cache.store_hits(), 0u);
  }
  auto again = [&] {
    vlm::ImageCache cache;
    cache.set_store(&store);
    const auto im = cache.get_file(source, 64 * 1024);
    EXPECT_EQ(im->data_url, first->data_url);
    EXPECT_EQ(im->jpeg_sha256, first->jpeg_sha256);
    EXPECT_EQ(im->width, first->width);
    EXPECT_EQ(im->source_width, first->source_width);
    return std::pair<size_t, size_t>{cache.encode_count(), cache.store_hits()};
  };
  EXPECT_EQ(again(), (std::pair<size_t, size_t>{0, 1}));
  ASSERT_EQ(std::distance(fs::directory_iterator(store.dir()), fs::directory_iterator()), 1);
  const fs::path file = fs::directory_iterator(store.dir())->path();
  // Cut short: ignored, encoded again, rewritten; then read again.
  fs::resize_file(file, fs::file_size(file) / 2);
  EXPECT_EQ(again(), (std::pair<size_t, size_t>{1, 0}));
  EXPECT_EQ(again(), (std::pair<size_t, size_t>{0, 1}));
  // Another encoder version's file: the same.
  {
    std::string bytes = slurp(file);
    const size_t at = bytes.find("\"encoder_version\":1");
    ASSERT_NE(at, std::string::npos);
    bytes.replace(at, 19, "\"encoder_version\":0");
    std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
  }
  EXPECT_EQ(again(), (std::pair<size_t, size_t>{1, 0}));
  EXPECT_EQ(again(), (std::pair<size_t, size_t>{0, 1}));
  EXPECT_EQ(store.ignored(), 2);
  std::fclose(log);
  const std::string said(text, size);
  std::free(text);
  EXPECT_NE(said.find(file.string() + ": cut short or damaged"), std::string::npos) << said;
  EXPECT_NE(said.find(file.string() + ": made by encoder version 0, not 1"), std::string::npos) << said;
  EXPECT_EQ(std::count(said.begin(), said.end(), '\n'), 2) << said;
}

TEST(BatchDrafting, BadInputIsReportedWithTheFileAndLine) {
  const fs::path dbp = rule_db("batch-bad");
  drafts::BatchImportOptions im;
  im.work_db = dbp;
  im.log = nullptr;
  im.inputs = {dbp.parent_path() / "missing.jsonl"};
  // No export yet: nothing says how the requests were shaped.
  EXPECT_THROW(drafts::import_batch(im), std::runtime_error);

  drafts::BatchExportOptions e;
  e.drafts = batch_options(dbp);
  e.drafts.layers = {covlm::Layer::L2};
  e.drafts.limit = 3;
  e.out_dir = dbp.parent_path() / "round0";
  const auto x = drafts::export_batch(e);
  EXPECT_EQ(x.requests, 3);
  EXPECT_THROW(drafts::export_batch(e), std::runtime_error) << "an existing round folder is never overwritten";
  try {
    drafts::import_batch(im);
    ADD_FAILURE() << "a missing input is an error";
  } catch (const std::runtime_error& err) {
    EXPECT_NE(std::string(err.what()).find("missing.jsonl"), std::string::npos) << err.what();
  }
  const fs::path bad = dbp.parent_path() / "bad.jsonl";
  {
    std::ofstream o(bad);
    o << "not json\n"
      << R"({"id":"x","response":{"status_code":200,"body":{}}})" << "\n"
      << R"({"custom_id":"a#1#b","response":{"body":{}}})" << "\n"
      << R"({"custom_id":"a#1#b","response":null,"error":null})" << "\n";
  }
  im.inputs = {bad};
  const auto r = drafts::import_batch(im);
  EXPECT_EQ(r.malformed, 4);
  ASSERT_EQ(r.problems.size(), 4u);
  EXPECT_NE(r.problems[0].find("bad.jsonl:1: not a JSON object"), std::string::npos) << r.problems[0];
  EXPECT_NE(r.problems[1].find("bad.jsonl:2: field 'custom_id'"), std::string::npos) << r.problems[1];
  EXPECT_NE(r.problems[2].find("bad.jsonl:3: field 'response.status_code'"), std::string::npos) << r.problems[2];
  EXPECT_NE(r.problems[3].find("bad.jsonl:4: neither"), std::string::npos) << r.problems[3];
  // The request files themselves are recognised, not read as answers.
  im.inputs = {e.out_dir / x.shards[0].file};
  const auto q = drafts::import_batch(im);
  EXPECT_EQ(q.skipped_input_files, 1);
  EXPECT_EQ(q.imported + q.malformed + q.unknown, 0);
}

}  // namespace
}  // namespace covlm
