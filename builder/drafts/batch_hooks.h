// How the drafts stage talks to an offline batch engine instead of a server (docs/batch-drafting.md):
// the drafter walks the items exactly as it does online (the same prompts, request keys, cache
// replays, checks and re-asks); where it would send a request, it asks the hooks for the answer
// a batch output file holds for it, and where there is none, hands the request to the hooks as
// pending (export-batch writes it as a line, import-batch counts it for the next round).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/vlm/image_cache.h"
#include "builder/vlm/image_encoding.h"
#include "builder/vlm/result.h"

namespace covlm::drafts {

// A request the drafter would send now.
struct PendingRequest {
  std::string match_id;     // item_id#attempt#request_key: what a batch line's custom_id is matched by
  std::string item_id, layer;
  int attempt = 1;
  std::string request_key;
  const std::string* body = nullptr;  // the exact JSON body the online client would POST (pending only)
  std::string body_sha256;
  const nlohmann::json* image_hashes = nullptr;  // the two images' records, as stored with the answer
};

// The match id of a request: readable (item, attempt) and unique (the request key).
std::string batch_match_id(const std::string& item_id, int attempt, const std::string& request_key);
// A batch line's custom_id: "covlm-" and 48 hex digits of the SHA-256 of the match id and the
// body's SHA-256, 54 characters of [A-Za-z0-9_-] (hosted batch APIs accept at most 64 of
// those). The export's manifest lists each custom_id with its item, attempt, request key and
// body SHA-256 (the prompt hash the request cache records, which import-batch then knows
// without encoding the images again): import-batch matches a line back through it.
std::string batch_custom_id(const std::string& match_id, const std::string& body_sha256);
// Whether a custom_id is of that form (else the older one: match id '#' body SHA-256).
bool is_hashed_custom_id(const std::string& custom_id);
// The match id and body SHA-256 of an older custom_id ("" for the hash when it has none).
std::pair<std::string, std::string> split_custom_id(const std::string& custom_id);

class BatchHooks {
 public:
  virtual ~BatchHooks() = default;
  // Whether the frame has anything for this pass (import-batch walks only the frames its files
  // name); the default: every frame.
  virtual bool wants_frame(const std::string& sample_id) const {
    (void)sample_id;
    return true;
  }
  // The answer the batch output holds for this request, as the online client would have
  // delivered it (status, HTTP code, content, raw body, error); nullopt when it holds none.
  virtual std::optional<vlm::Result> answer(const PendingRequest& request) = 0;
  // Images known by their records (import-batch: those export-batch encoded), so the walk
  // need not encode them again; answers then carry body_sha256 from their custom_id.
  virtual std::vector<vlm::EncodedImage> known_images() const { return {}; }
  // Encoded images kept across rounds (export-batch's on-disk cache); null: none.
  virtual vlm::EncodedStore* image_store() { return nullptr; }
  // Whether pending() needs the request's body (export-batch does; import-batch only counts).
  virtual bool wants_bodies() const { return true; }
  // A request without an answer: the next round's work (body null unless wants_bodies()).
  virtual void pending(const PendingRequest& request) = 0;
};

}  // namespace covlm::drafts
