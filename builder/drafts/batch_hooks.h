// How the drafts stage talks to an offline batch engine instead of a server (docs/batch-drafting.md):
// the drafter walks the items exactly as it does online (the same prompts, request keys, cache
// replays, checks and re-asks); where it would send a request, it asks the hooks for the answer
// a batch output file holds for it, and where there is none, hands the request to the hooks as
// pending (export-batch writes it as a line, import-batch counts it for the next round).
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "builder/vlm/result.h"

namespace covlm::drafts {

// A request the drafter would send now.
struct PendingRequest {
  std::string custom_id;    // item_id#attempt#request_key: the line's id in the batch files
  std::string item_id, layer;
  int attempt = 1;
  std::string request_key;
  const std::string* body = nullptr;  // the exact JSON body the online client would POST (pending only)
  std::string body_sha256;
};

// custom_id of a request: readable (item, attempt) and unique (the request key).
std::string batch_custom_id(const std::string& item_id, int attempt, const std::string& request_key);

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
  // Whether pending() needs the request's body (export-batch does; import-batch only counts).
  virtual bool wants_bodies() const { return true; }
  // A request without an answer: the next round's work (body null unless wants_bodies()).
  virtual void pending(const PendingRequest& request) = 0;
};

}  // namespace covlm::drafts
