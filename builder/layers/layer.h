// The four annotation layers and the item ids built from them: the one name table and the one
// parser every module uses ("{sample_id}.L2", "{sample_id}.L3.{template_id}", "{sample_id}.L4").
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>

namespace covlm {

enum class Layer { L1, L2, L3, L4 };

// The layers drafted by the model and judged by reviewers, in pipeline order.
inline constexpr std::array<Layer, 3> kDraftedLayers = {Layer::L2, Layer::L3, Layer::L4};

std::string_view layer_name(Layer l);         // "L1" .. "L4"
std::optional<Layer> parse_layer(std::string_view name);
// What a reviewer calls an item of the layer: "scene description", "QA record", "rationale".
std::string_view layer_item_noun(Layer l);
bool is_drafted_layer(std::string_view name);

struct ItemId {
  std::string sample_id;
  Layer layer = Layer::L2;
  std::string template_id;  // L3 only
};

std::string format_item_id(const std::string& sample_id, Layer layer, const std::string& template_id = "");
inline std::string format_item_id(const ItemId& id) { return format_item_id(id.sample_id, id.layer, id.template_id); }

// Empty when `id` is not an item id; `why` (if given) then says what was expected.
std::optional<ItemId> parse_item_id(std::string_view id, std::string* why = nullptr);

}  // namespace covlm
