// Standard base64 (RFC 4648, '+' '/', '=' padding): images travel to the VLM server as
// data:image/jpeg;base64 URLs. Written here because it is twenty lines and has no surprises.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace covlm::vlm {

// `prefix` (a data URL's "data:image/jpeg;base64,"), then the encoding: one allocation, where
// a concatenation would copy the encoding again.
std::string base64_encode(std::string_view bytes, std::string_view prefix = {});
// The decoded bytes, or nullopt when `text` is not canonical padded base64 (no whitespace).
std::optional<std::string> base64_decode(std::string_view text);

}  // namespace covlm::vlm
