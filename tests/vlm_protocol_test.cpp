// The VLM client's pure parts: the request body, reading replies and error bodies, backoff,
// endpoint choice, key redaction. No network here; vlm_client_test.cpp runs a real server.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <set>

#include "builder/vlm/api_key.h"
#include "builder/vlm/backoff.h"
#include "builder/vlm/chat_reply.h"
#include "builder/vlm/chat_request.h"
#include "builder/vlm/endpoints.h"

namespace covlm::vlm {
namespace {
using nlohmann::json;

TEST(VlmClientProtocol, BodyFollowsTheSpec) {
  Request r;
  r.caller_id = "val_000001/L2";
  r.parts = {text_part("Image 1: ego front camera."), image_part("QUJD"),
             text_part("Image 2: roadside camera."), image_part("data:image/png;base64,REVG"),
             text_part("Describe.")};
  r.schema_json = R"({"type":"object","properties":{"a":{"type":"string"}},"required":["a"]})";
  r.schema_name = "l2_description";
  const json body = json::parse(build_chat_body({"qwen", 0.0, 42, 512, ""}, r));
  EXPECT_EQ(body["model"], "qwen");
  EXPECT_EQ(body["temperature"], 0);
  EXPECT_EQ(body["seed"], 42);
  EXPECT_EQ(body["max_tokens"], 512);
  ASSERT_EQ(body["messages"].size(), 1u);
  EXPECT_EQ(body["messages"][0]["role"], "user");
  const json& content = body["messages"][0]["content"];
  ASSERT_EQ(content.size(), 5u);
  EXPECT_EQ(content[0], json({{"type", "text"}, {"text", "Image 1: ego front camera."}}));
  EXPECT_EQ(content[1]["type"], "image_url");
  EXPECT_EQ(content[1]["image_url"]["url"], "data:image/jpeg;base64,QUJD");  // prefix added
  EXPECT_EQ(content[3]["image_url"]["url"], "data:image/png;base64,REVG");   // kept as given
  EXPECT_EQ(content[4]["text"], "Describe.");
  EXPECT_EQ(body["response_format"],
            json::parse(R"({"type":"json_schema","json_schema":{"name":"l2_description",
              "schema":{"type":"object","properties":{"a":{"type":"string"}},"required":["a"]},
              "strict":true}})"));
}

TEST(VlmClientProtocol, NoSchemaMeansNoResponseFormat) {
  Request r;
  r.parts = {text_part("hello")};
  const json body = json::parse(build_chat_body({"m", 0.0, 1, 8, ""}, r));
  EXPECT_FALSE(body.contains("response_format"));
}

TEST(VlmClientProtocol, InvalidRequestsAreRejected) {
  Request empty;
  empty.caller_id = "x";
  EXPECT_THROW(validate_request(empty), std::invalid_argument);
  Request bad_schema;
  bad_schema.parts = {text_part("t")};
  bad_schema.schema_json = "{not json";
  EXPECT_THROW(validate_request(bad_schema), std::invalid_argument);
  Request bad_name = bad_schema;
  bad_name.schema_json = "{}";
  bad_name.schema_name = "has space";
  EXPECT_THROW(validate_request(bad_name), std::invalid_argument);
  Request no_image;
  no_image.parts = {image_part(std::string())};
  EXPECT_THROW(validate_request(no_image), std::invalid_argument);
}

TEST(VlmClientProtocol, ReadsAReply) {
  ChatReply reply;
  const std::string body = R"({"id":"c1","object":"chat.completion","model":"Qwen/Qwen3-VL-32B",
    "choices":[{"index":0,"message":{"role":"assistant","content":"{\"a\":1}",
    "reasoning_content":"thinking"},"finish_reason":"stop"}],
    "usage":{"prompt_tokens":1200,"completion_tokens":34,"total_tokens":1234}})";
  ASSERT_EQ(parse_chat_reply(body, reply), "");
  EXPECT_EQ(reply.content, R"({"a":1})");
  EXPECT_EQ(reply.finish_reason, "stop");
  EXPECT_EQ(reply.model, "Qwen/Qwen3-VL-32B");
  EXPECT_EQ(reply.reasoning_content, "thinking");
  EXPECT_EQ(reply.prompt_tokens, 1200);
  EXPECT_EQ(reply.completion_tokens, 34);
}

TEST(VlmClientProtocol, UnusableRepliesSayWhy) {
  ChatReply reply;
  EXPECT_NE(parse_chat_reply("{not json", reply).find("not valid JSON"), std::string::npos);
  EXPECT_NE(parse_chat_reply("[1]", reply).find("not a JSON object"), std::string::npos);
  EXPECT_NE(parse_chat_reply(R"({"choices":[]})", reply).find("no choices"), std::string::npos);
  EXPECT_NE(parse_chat_reply(R"({"model":"m"})", reply).find("no choices"), std::string::npos);
  EXPECT_NE(
      parse_chat_reply(R"({"choices":[{"message":{"content":null}}]})", reply).find("content"),
      std::string::npos);
}

TEST(VlmClientProtocol, ParsesBothErrorShapes) {
  EXPECT_EQ(
      parse_error_message(
          R"({"object":"error","message":"This model's maximum context length is 32768 tokens.","type":"BadRequestError","param":null,"code":400})"),
      "This model's maximum context length is 32768 tokens.");
  EXPECT_EQ(
      parse_error_message(
          R"({"error":{"message":"The model `x` does not exist.","type":"NotFoundError","param":null,"code":404}})"),
      "The model `x` does not exist.");
  EXPECT_EQ(parse_error_message(R"({"error":"rate limited"})"), "rate limited");
  EXPECT_EQ(parse_error_message("<html>502 Bad Gateway</html>"), "<html>502 Bad Gateway</html>");
  EXPECT_EQ(parse_error_message(""), "(empty body)");
  EXPECT_EQ(parse_error_message(std::string(1000, 'x')).size(), 303u);
}

TEST(VlmClientBackoff, FullJitterStaysUnderTheCappedExponential) {
  JitterRng rng(1);
  for (int retry = 1; retry <= 12; ++retry) {
    const double ceiling = std::min(2.0, 0.1 * std::ldexp(1.0, retry - 1));
    double largest = 0;
    for (int i = 0; i < 200; ++i) {
      const double d = full_jitter_delay_s(retry, 0.1, 2.0, rng);
      ASSERT_GE(d, 0.0);
      ASSERT_LT(d, ceiling);
      largest = std::max(largest, d);
    }
    EXPECT_GT(largest, 0.8 * ceiling);  // jitter covers the range, not just its bottom
  }
}

TEST(VlmClientBackoff, SameSeedSameWaits) {
  JitterRng a(99), b(99), c(100);
  std::vector<double> wa, wb, wc;
  for (int i = 1; i <= 5; ++i) {
    wa.push_back(full_jitter_delay_s(i, 1, 60, a));
    wb.push_back(full_jitter_delay_s(i, 1, 60, b));
    wc.push_back(full_jitter_delay_s(i, 1, 60, c));
  }
  EXPECT_EQ(wa, wb);
  EXPECT_NE(wa, wc);
}

TEST(VlmClientBackoff, RetryableStatuses) {
  for (long s : {429L, 500L, 502L, 503L, 504L}) EXPECT_TRUE(is_retryable_http_status(s)) << s;
  for (long s : {200L, 400L, 401L, 403L, 404L, 413L, 422L, 501L})
    EXPECT_FALSE(is_retryable_http_status(s)) << s;
}

TEST(VlmClientEndpoints, UrlsAndCredentials) {
  EXPECT_EQ(chat_completions_url("http://127.0.0.1:8000"),
            "http://127.0.0.1:8000/v1/chat/completions");
  EXPECT_EQ(chat_completions_url("http://h:8000/"), "http://h:8000/v1/chat/completions");
  EXPECT_EQ(chat_completions_url("https://h/v1"), "https://h/v1/chat/completions");
  EXPECT_EQ(chat_completions_url("http://h/proxy/v1/"), "http://h/proxy/v1/chat/completions");
  EXPECT_THROW(chat_completions_url("ftp://h"), std::invalid_argument);
  EXPECT_EQ(without_credentials("http://user:pw@h:1/x@y"), "http://h:1/x@y");
  EXPECT_EQ(without_credentials("http://h:1/a"), "http://h:1/a");
}

TEST(VlmClientEndpoints, LeastInFlightThenListOrder) {
  EndpointPool pool({"http://a", "http://b", "http://c"}, 2);
  const auto now = Clock::now();
  std::vector<int> order;
  for (int i = 0; i < 6; ++i) {
    const int e = pool.pick({}, now);
    order.push_back(e);
    pool.started(e);
  }
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2, 0, 1, 2}));
  EXPECT_EQ(pool.pick({}, now), -1);  // every endpoint at its cap
  pool.succeeded(1);
  EXPECT_EQ(pool.pick({}, now), 1);
}

TEST(VlmClientEndpoints, FailingEndpointCoolsDownThenGetsOneProbe) {
  EndpointPool pool({"http://dead", "http://alive"}, 4);
  const auto now = Clock::now();
  pool.started(0);
  pool.failed(0, now, 1.0);
  EXPECT_EQ(pool.pick({}, now), 1);  // cooling down: not used even with nothing in flight
  ASSERT_TRUE(pool.next_cooldown_end(now).has_value());
  const auto later = now + std::chrono::seconds(2);
  pool.started(1);
  pool.started(1);
  EXPECT_EQ(pool.pick({}, later), 0);  // probation: one probe...
  pool.started(0);
  EXPECT_EQ(pool.pick({}, later), 1);  // ...and only one
  pool.succeeded(0);
  pool.started(0);
  pool.started(0);
  EXPECT_EQ(pool.pick({}, later), 0);  // healthy again: full share (2 vs 2, list order)
}

TEST(VlmClientEndpoints, RetryAvoidsTheEndpointThatFailedIt) {
  EndpointPool pool({"http://a", "http://b"}, 1);
  const auto now = Clock::now();
  const std::vector<uint16_t> failed_at_a{1, 0};
  EXPECT_EQ(pool.pick(failed_at_a, now), 1);
  pool.started(1);
  EXPECT_EQ(pool.pick(failed_at_a, now), -1);  // waits for b rather than going back to a
  EXPECT_EQ(pool.pick({}, now), 0);            // a fresh request may use a
  const std::vector<uint16_t> failed_at_both{1, 1};
  EXPECT_EQ(pool.pick(failed_at_both, now), 0);
}

TEST(VlmClientApiKey, RedactsEveryOccurrence) {
  EXPECT_EQ(redact("Bearer sk-123 and sk-123!", "sk-123"), "Bearer <redacted> and <redacted>!");
  EXPECT_EQ(redact("nothing", ""), "nothing");
  EXPECT_EQ(read_api_key(""), "");
  ::unsetenv("COVLM_TEST_SURELY_UNSET_KEY");
  try {
    read_api_key("COVLM_TEST_SURELY_UNSET_KEY");
    FAIL() << "expected a throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("COVLM_TEST_SURELY_UNSET_KEY"), std::string::npos);
  }
}

}  // namespace
}  // namespace covlm::vlm
