#include "builder/layers/layer.h"

namespace covlm {
namespace {

struct LayerRow {
  Layer layer;
  std::string_view name, noun;
};
constexpr LayerRow kLayers[] = {
    {Layer::L1, "L1", "object evidence"},
    {Layer::L2, "L2", "scene description"},
    {Layer::L3, "L3", "QA record"},
    {Layer::L4, "L4", "rationale"},
};

const LayerRow& row(Layer l) { return kLayers[static_cast<int>(l)]; }

}  // namespace

std::string_view layer_name(Layer l) { return row(l).name; }
std::string_view layer_item_noun(Layer l) { return row(l).noun; }

std::optional<Layer> parse_layer(std::string_view name) {
  for (const auto& r : kLayers)
    if (r.name == name) return r.layer;
  return std::nullopt;
}

bool is_drafted_layer(std::string_view name) {
  const auto l = parse_layer(name);
  return l && *l != Layer::L1;
}

std::string format_item_id(const std::string& sample_id, Layer layer, const std::string& template_id) {
  std::string id = sample_id + "." + std::string(layer_name(layer));
  if (!template_id.empty()) id += "." + template_id;
  return id;
}

std::optional<ItemId> parse_item_id(std::string_view id, std::string* why) {
  auto fail = [&](std::string msg) -> std::optional<ItemId> {
    if (why) *why = "'" + std::string(id) + "' is not an item id: " + msg +
                    " (expected SAMPLE.L2, SAMPLE.L3.TEMPLATE or SAMPLE.L4, e.g. val_000012.L3.relative_distance_1)";
    return std::nullopt;
  };
  // Sample ids and template ids hold no dots; the layer is the field after the first one.
  const size_t a = id.find('.');
  if (a == std::string_view::npos || a == 0) return fail("no sample id before a '.'");
  const size_t b = id.find('.', a + 1);
  const std::string_view layer = id.substr(a + 1, b == std::string_view::npos ? std::string_view::npos : b - a - 1);
  const auto l = parse_layer(layer);
  if (!l || *l == Layer::L1) return fail("'" + std::string(layer) + "' is not a drafted layer (L2, L3, L4)");
  ItemId out{std::string(id.substr(0, a)), *l, ""};
  if (b != std::string_view::npos) out.template_id = std::string(id.substr(b + 1));
  if (*l == Layer::L3 && out.template_id.empty()) return fail("an L3 item names its template");
  if (*l != Layer::L3 && b != std::string_view::npos) return fail("only L3 items name a template");
  if (out.template_id.find('.') != std::string::npos) return fail("a template id holds no '.'");
  return out;
}

}  // namespace covlm
