// The layer vocabulary and item ids: one table, one parser, and the ids the database stores.
#include <gtest/gtest.h>

#include "builder/layers/layer.h"
#include "db/drafts_db.h"

namespace covlm {
namespace {

TEST(LayerNames, RoundTripEveryLayer) {
  for (const Layer l : {Layer::L1, Layer::L2, Layer::L3, Layer::L4}) {
    const auto back = parse_layer(layer_name(l));
    ASSERT_TRUE(back.has_value()) << layer_name(l);
    EXPECT_EQ(*back, l);
  }
  EXPECT_FALSE(parse_layer("L5"));
  EXPECT_FALSE(parse_layer("l2"));
  EXPECT_FALSE(is_drafted_layer("L1"));
  EXPECT_TRUE(is_drafted_layer("L4"));
  EXPECT_EQ(layer_item_noun(Layer::L3), "QA record");
}

TEST(ItemIds, FormatAndParseAgree) {
  const ItemId l3{"val_000012", Layer::L3, "relative_distance_1"};
  EXPECT_EQ(format_item_id(l3), "val_000012.L3.relative_distance_1");
  EXPECT_EQ(db::item_id_for("val_000012", "L3", "relative_distance_1"), format_item_id(l3));
  const auto p = parse_item_id("val_000012.L3.relative_distance_1");
  ASSERT_TRUE(p);
  EXPECT_EQ(p->sample_id, "val_000012");
  EXPECT_EQ(p->layer, Layer::L3);
  EXPECT_EQ(p->template_id, "relative_distance_1");
  const auto l4 = parse_item_id("train_000001.L4");
  ASSERT_TRUE(l4);
  EXPECT_EQ(l4->layer, Layer::L4);
  EXPECT_TRUE(l4->template_id.empty());
}

TEST(ItemIds, MalformedIdsAreRefusedWithTheExpectedForm) {
  for (const char* bad : {"", "val_000012", ".L2", "val_000012.L1", "val_000012.L5", "val_000012.L3",
                          "val_000012.L2.relative_distance_1", "val_000012.L3.a.b"}) {
    std::string why;
    EXPECT_FALSE(parse_item_id(bad, &why)) << bad;
    EXPECT_NE(why.find("SAMPLE.L3.TEMPLATE"), std::string::npos) << why;
  }
  EXPECT_THROW(db::item_id_for("val_000012", "L9"), std::invalid_argument);
}

}  // namespace
}  // namespace covlm
