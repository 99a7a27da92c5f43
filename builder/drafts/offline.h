// The offline drafter: deterministic drafts composed from the records alone, for dry runs and
// the sample pipeline without a server. Its answers have the shape a model's would (the same
// schema, the same checks), and every version it writes is marked drafter "offline".
#pragma once

#include <nlohmann/json.hpp>

#include "builder/frame/frame_context.h"
#include "builder/layers/templates.h"
#include "builder/rules.h"

namespace covlm::drafts {

inline constexpr const char* kOfflineModel = "covlm-offline-drafter-v1";

nlohmann::json offline_l2(const FrameContext& ctx);
nlohmann::json offline_l3(const FrameContext& ctx, const CdqaItem& item, const CdqaTemplate& tpl, const Rules& rules);
nlohmann::json offline_l4(const FrameContext& ctx, const Rules& rules);

}  // namespace covlm::drafts
