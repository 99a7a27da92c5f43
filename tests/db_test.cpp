#include <gtest/gtest.h>

#include "db/drafts_db.h"
#include "db/request_cache.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm::db {
namespace {

TEST(WorkDb, CreatesSchemaAndRefusesANewerOne) {
  const auto path = testing::temp_dir("db-schema") / "work.db";
  { WorkDb db(path); EXPECT_EQ(db.conn().user_version(), kSchemaVersion); }
  { Connection c(path, false, Durability::Full); c.set_user_version(kSchemaVersion + 1); }
  EXPECT_THROW(WorkDb db(path), SqliteError);
}

TEST(WorkDb, MigratesVersionOneToTheRequestCacheAndTheDrafts) {
  const auto path = testing::temp_dir("db-migrate") / "work.db";
  {
    WorkDb db(path);
    db.set_meta("k", "v");
    db.conn().exec("DROP TABLE request_cache; DROP TABLE draft_attempts; DROP TABLE check_results; "
                   "DROP TABLE item_versions; DROP TABLE items;");
    db.conn().set_user_version(1);
  }
  WorkDb db(path);
  EXPECT_EQ(db.conn().user_version(), kSchemaVersion);
  EXPECT_EQ(db.meta("k"), "v");
  EXPECT_EQ(cached_response_count(db.conn()), 0);
  EXPECT_TRUE(items(db.conn()).empty());
}

TEST(WorkDb, MigratesVersionTwoToTheDrafts) {
  const auto path = testing::temp_dir("db-migrate-2") / "work.db";
  {
    WorkDb db(path);
    db.conn().exec("DROP TABLE draft_attempts; DROP TABLE check_results; DROP TABLE item_versions; DROP TABLE items;");
    db.conn().set_user_version(2);
  }
  WorkDb db(path);
  EXPECT_EQ(db.conn().user_version(), kSchemaVersion);
  EXPECT_TRUE(current_versions(db.conn()).empty());
}

TEST(DraftsDb, VersionsAreAppendOnlyAndTheLatestIsCurrent) {
  const auto path = testing::temp_dir("db-versions") / "work.db";
  WorkDb db(path);
  FrameRecord f;
  f.sample_id = "val_000001";
  f.split = "val";
  f.sequence_id = "0001";
  db.replace_frames("0001", {f});
  upsert_items(db.conn(), {{"val_000001.L2", "L2", "val_000001", "", 0}});
  EXPECT_EQ(undrafted_item_ids(db.conn(), "L2"), std::vector<std::string>{"val_000001.L2"});
  ItemVersion v;
  v.item_id = "val_000001.L2";
  v.version_no = 1;
  v.origin = "drafted";
  v.content_json = R"({"ego_view":"a"})";
  v.draft_status = "passed";
  v.checks = {{"schema", true, {}}, {"direction", false, {"'left' about [E1]"}}};
  ASSERT_TRUE(insert_version(db.conn(), v));
  EXPECT_FALSE(insert_version(db.conn(), v));  // the same version number twice: refused
  v.version_no = 2;
  v.origin = "corrected";
  v.content_json = R"({"ego_view":"b"})";
  ASSERT_TRUE(insert_version(db.conn(), v));
  const auto cur = current_version(db.conn(), "val_000001.L2");
  ASSERT_TRUE(cur);
  EXPECT_EQ(cur->version_no, 2);
  EXPECT_EQ(cur->origin, "corrected");
  ASSERT_EQ(cur->checks.size(), 2u);
  EXPECT_FALSE(cur->checks[1].passed);
  EXPECT_EQ(cur->checks[1].messages[0], "'left' about [E1]");
  EXPECT_EQ(current_versions(db.conn()).size(), 1u);
  EXPECT_TRUE(undrafted_item_ids(db.conn(), "L2").empty());
}

TEST(WorkDb, MetaAndStageProgress) {
  WorkDb db(testing::temp_dir("db-meta") / "work.db");
  db.set_meta("rules_version", "rules-v1");
  db.set_meta("rules_version", "rules-v2");
  EXPECT_EQ(db.meta("rules_version"), "rules-v2");
  EXPECT_FALSE(db.meta("missing").has_value());
  db.mark_stage_done("evidence", "0003", "d1");
  db.mark_stage_done("cdqa", "0003", "d2");
  EXPECT_TRUE(db.stage_done("evidence", "0003", "d1"));
  EXPECT_FALSE(db.stage_done("evidence", "0003", "other-digest"));
  db.clear_stages({"cdqa"}, "0003");
  EXPECT_FALSE(db.stage_done("cdqa", "0003", "d2"));
  EXPECT_TRUE(db.stage_done("evidence", "0003", "d1"));
}

TEST(WorkDb, TransactionRollsBackUnlessCommitted) {
  WorkDb db(testing::temp_dir("db-tx") / "work.db");
  {
    Transaction tx(db.conn());
    db.set_meta("a", "1");
  }
  EXPECT_FALSE(db.meta("a").has_value());
  {
    Transaction tx(db.conn());
    db.set_meta("a", "1");
    tx.commit();
  }
  EXPECT_EQ(db.meta("a"), "1");
}

TEST(RequestCache, KeyIsCanonicalAndStoreReplaces) {
  const nlohmann::json p1 = {{"temperature", 0}, {"seed", 7}, {"max_tokens", 512}};
  const nlohmann::json p2 = {{"max_tokens", 512}, {"seed", 7}, {"temperature", 0}};
  const auto k = request_key("qwen3-vl-32b", p1, "prompt", {"aa", "bb"});
  EXPECT_EQ(k, request_key("qwen3-vl-32b", p2, "prompt", {"aa", "bb"}));
  EXPECT_NE(k, request_key("qwen3-vl-32b", p1, "prompt", {"bb", "aa"}));
  EXPECT_NE(k, request_key("qwen3-vl-32b", p1, "prompt.", {"aa", "bb"}));

  WorkDb db(testing::temp_dir("db-cache") / "work.db");
  EXPECT_FALSE(lookup_response(db.conn(), k).has_value());
  CachedResponse r;
  r.request_key = k;
  r.model = "qwen3-vl-32b";
  r.server_model = "Qwen/Qwen3-VL-32B-Instruct";
  r.params_json = p1.dump();
  r.status = "http_error";
  r.http_code = 503;
  store_response(db.conn(), r);
  r.status = "ok";
  r.http_code = 200;
  r.content = "{\"ego_view\": \"...\"}";
  r.attempts = 2;
  store_response(db.conn(), r);
  const auto got = lookup_response(db.conn(), k);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->status, "ok");
  EXPECT_EQ(got->content, r.content);
  EXPECT_EQ(got->attempts, 2);
  EXPECT_EQ(cached_response_count(db.conn()), 1);
  EXPECT_EQ(cached_response_count(db.conn(), "ok"), 1);
}

}  // namespace
}  // namespace covlm::db
