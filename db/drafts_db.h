// The annotation items (L2 descriptions, L3 records, L4 rationales), the versions of their text
// with provenance, the drafting attempts and the check results (work-database schema v3).
// Versions are append-only: a correction or a regenerated draft is a new version, and the
// current version of an item is its highest version number.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "db/sqlite.h"

namespace covlm::db {

const char* drafts_schema_v3();

struct Item {
  std::string item_id;      // "{sample_id}.L2", "{sample_id}.L3.{template_id}", "{sample_id}.L4"
  std::string layer;        // L2, L3, L4
  std::string sample_id;
  std::string template_id;  // L3 only
  int position = 0;         // order within the frame
};

std::string item_id_for(const std::string& sample_id, const std::string& layer, const std::string& template_id = "");

struct CheckRecord {
  std::string check;   // schema, direction, object_source, target_separation, future_exclusion, rule_answer
  bool passed = true;
  std::vector<std::string> messages;
};

struct ItemVersion {
  int64_t version_id = 0;
  std::string item_id;
  int version_no = 0;
  std::string origin;        // drafted, offline, corrected, regenerated
  std::string content_json;  // the annotation, canonical JSON
  std::string draft_status;  // passed, failed_checks
  int attempts = 0;          // drafting attempts that led to it
  // Provenance. Never the API key.
  std::string drafter;       // http, offline, reviewer
  std::string model, server_model, params_json, prompt_sha256, prompts_version, image_hashes_json, request_key;
  std::string author, note;
  std::vector<CheckRecord> checks;
};

struct DraftAttempt {
  std::string item_id;
  int attempt = 0;
  std::string request_key;
  std::string status;         // passed, failed_checks, truncated, http_error, transport_error, bad_response
  std::string failures_json;  // JSON list of strings
};

// Registers items (existing ids are left as they are).
void upsert_items(Connection& c, const std::vector<Item>& items);
std::vector<Item> items(Connection& c, const std::string& layer = "", const std::string& sample_id = "");
// Items of the layer without any version.
std::vector<std::string> undrafted_item_ids(Connection& c, const std::string& layer);

// Appends a version; returns its id, or nullopt when that version number already exists (a
// second drafting process got there first).
std::optional<int64_t> insert_version(Connection& c, const ItemVersion& v);
std::optional<ItemVersion> current_version(Connection& c, const std::string& item_id);
// One version by number, with its checks.
std::optional<ItemVersion> item_version(Connection& c, const std::string& item_id, int version_no);
std::vector<ItemVersion> current_versions(Connection& c, const std::string& layer = "");
void replace_checks(Connection& c, int64_t version_id, const std::vector<CheckRecord>& checks,
                    const std::string& draft_status);

void record_attempt(Connection& c, const DraftAttempt& a);
std::vector<DraftAttempt> attempts(Connection& c, const std::string& item_id);

}  // namespace covlm::db
