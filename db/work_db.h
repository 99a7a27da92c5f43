// The work database: schema, migrations (PRAGMA user_version) and every SQL statement the
// builder's rule stages use. Other modules never write SQL.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/layers/cdqa.h"
#include "builder/layers/records.h"
#include "db/sqlite.h"

namespace covlm::db {

inline constexpr int kSchemaVersion = 10;

class WorkDb {
 public:
  // Creates the file and the schema if needed; migrates older schemas; refuses newer ones.
  explicit WorkDb(const std::filesystem::path& path, Durability durability = Durability::Full);
  // For commands that only read (status, sheets, export, stats, the audit report, eval): opens
  // read-only (Connection::ReadOnly), so a read-only file in a read-only folder can be read. An
  // older schema is migrated first when the file can be written, else refused naming the file.
  WorkDb(const std::filesystem::path& path, Connection::ReadOnly);
  Connection& conn() { return *conn_; }

  // Key/value provenance (toolkit version, rules version and hash, source root, split file).
  void set_meta(const std::string& key, const std::string& value);
  std::optional<std::string> meta(const std::string& key);
  std::map<std::string, std::string> all_meta();

  // `PRAGMA quick_check`; throws naming the file when the database is damaged. A build runs it
  // on open, before writing anything on top of a damaged file.
  void check_integrity();

  // Resumption: a stage is done for a sequence when its rows were committed with the inputs'
  // digest; writing a stage for a sequence clears the marks of the stages that read it (which
  // ones: the builder's stage table, builder/build.h).
  bool stage_done(const std::string& stage, const std::string& sequence_id, const std::string& digest);
  void mark_stage_done(const std::string& stage, const std::string& sequence_id, const std::string& digest);
  void clear_stages(const std::vector<std::string>& stages, const std::string& sequence_id);
  int stage_sequences_done(const std::string& stage);

  // keyframes (replacing a sequence's frames deletes its rows in every later layer)
  void replace_frames(const std::string& sequence_id, const std::vector<FrameRecord>& frames);
  std::vector<FrameRecord> frames(const std::string& sequence_id = "");
  std::vector<std::string> sequences();

  // evidence
  void replace_objects(const std::string& sample_id, const std::vector<ObjectRecord>& objects);
  std::vector<ObjectRecord> objects(const std::string& sample_id);

  // Which motion rule decided each sequence (rules-v3 "Motion states: parked or queued"),
  // written with the sequence's objects.
  void replace_sequence_motion(const SequenceMotionRecord& r);
  std::vector<SequenceMotionRecord> sequence_motion();

  // planning
  void replace_plan(const std::string& sample_id, const PlanningTarget& plan);
  std::optional<PlanningTarget> plan(const std::string& sample_id);

  // cdqa
  void replace_cdqa(const std::string& sample_id, const FrameCdqa& cdqa,
                    const std::vector<Condition>& conditions);
  std::vector<CatalogEntry> catalog(const std::string& sample_id);
  std::vector<CdqaItem> cdqa_items(const std::string& sample_id);
  std::vector<std::pair<std::string, nlohmann::json>> bundles(const std::string& sample_id);

 private:
  void migrate();
  std::unique_ptr<Connection> conn_;
};

}  // namespace covlm::db
