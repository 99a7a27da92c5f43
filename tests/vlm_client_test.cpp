// The VLM client against a real HTTP server on 127.0.0.1 (cpp-httplib, ephemeral port) that is
// told per request, by a JSON directive in the first text part, how to misbehave. Attempts and
// concurrency are counted server-side. Timeouts and backoff are short so the file runs in a few
// seconds.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "builder/util/sha256.h"
#include "builder/vlm/client.h"
#include "tests/dead_port.h"
#include "tests/loopback_listen.h"

namespace covlm::vlm {
namespace {
using nlohmann::json;
using namespace std::chrono_literals;
using covlm::testing::DeadPort;

// ---- The scripted server -------------------------------------------------------------------
// Directive fields (all optional): key (counts attempts), fail_times (the first n attempts
// misbehave; -1 = all), fail_with ("status", "malformed", "no_choices", "drop", "slow",
// "echo_auth"), status, retry_after, shape ("flat" or "nested"), message, delay_ms (slow, and
// before every answer), finish_reason (of the good answer).
class FakeVlmServer {
 public:
  FakeVlmServer() {
    server_.new_task_queue = [] { return new httplib::ThreadPool(24); };
    server_.set_keep_alive_timeout(1);
    server_.set_tcp_nodelay(true);  // else Nagle and delayed ACKs add ~40 ms per answer
    server_.Post("/v1/chat/completions",
                 [this](const httplib::Request& req, httplib::Response& res) { handle(req, res); });
    port_ = testing::bind_loopback(server_);
    if (port_ <= 0) throw std::runtime_error("FakeVlmServer: listen failed");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(1ms);
  }
  ~FakeVlmServer() {
    stopping_ = true;
    server_.stop();
    thread_.join();
  }

  std::string base_url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  int attempts(const std::string& key) const { return get(attempts_, key); }
  int answered_ok(const std::string& key) const { return get(ok_, key); }
  json body(const std::string& key) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return bodies_.at(key);
  }
  std::string raw_body(const std::string& key) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return raw_bodies_.at(key);
  }
  std::string header(const std::string& key, const std::string& name) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return headers_.at(key).count(name) ? headers_.at(key).find(name)->second : "";
  }
  int max_concurrent() const { return max_concurrent_; }
  int total() const { return total_; }
  std::map<std::string, int> all_ok() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return ok_;
  }

 private:
  int get(const std::map<std::string, int>& m, const std::string& key) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = m.find(key);
    return it == m.end() ? 0 : it->second;
  }

  void sleep_ms(int ms) const {
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
    while (!stopping_ && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(5ms);
  }

  void handle(const httplib::Request& req, httplib::Response& res) {
    const int now_in = ++concurrent_;
    for (int seen = max_concurrent_;
         now_in > seen && !max_concurrent_.compare_exchange_weak(seen, now_in);) {
    }
    ++total_;
    respond(req, res);
    --concurrent_;
  }

  void respond(const httplib::Request& req, httplib::Response& res) {
    const json body = json::parse(req.body, nullptr, false);
    json d = json::object();
    if (body.is_object()) {
      const json text = body["messages"][0]["content"][0]["text"];
      if (text.is_string()) d = json::parse(text.get<std::string>(), nullptr, false);
      if (!d.is_object()) d = json::object();
    }
    const std::string key = d.value("key", "");
    int attempt = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      attempt = ++attempts_[key];
      bodies_[key] = body;
      raw_bodies_[key] = req.body;
      headers_[key] = {req.headers.begin(), req.headers.end()};
    }
    sleep_ms(d.value("delay_ms", 0));
    const int fail_times = d.value("fail_times", 0);
    const bool fail = fail_times < 0 || attempt <= fail_times;
    const std::string how = d.value("fail_with", "status");
    if (fail) {
      if (how == "status" || how == "echo_auth") {
        const int status = d.value("status", 503);
        std::string message = d.value("message", "scripted failure");
        if (how == "echo_auth") message = "rejected " + req.get_header_value("Authorization");
        const json err =
            d.value("shape", "nested") == "flat"
                ? json{{"object", "error"},
                       {"message", message},
                       {"type", "BadRequestError"},
                       {"code", status}}
                : json{{"error", {{"message", message}, {"type", "Error"}, {"code", status}}}};
        res.status = status;
        if (d.contains("retry_after"))
          res.set_header("Retry-After", d["retry_after"].get<std::string>());
        res.set_content(err.dump(), "application/json");
        return;
      }
      if (how == "malformed") {
        res.set_content(R"({"choices": [ {"message": )", "application/json");
        return;
      }
      if (how == "no_choices") {
        res.set_content(R"({"object":"chat.completion","model":"m","choices":[]})",
                        "application/json");
        return;
      }
      if (how == "drop") {
        // Promise a long body, send a piece, then give up: the connection closes mid-response.
        const std::string piece = R"({"choices":[{"message":{"content":")";
        res.set_content_provider(piece.size() * 10, "application/json",
                                 [piece](size_t, size_t, httplib::DataSink& sink) {
                                   sink.write(piece.data(), piece.size());
                                   return false;
                                 });
        return;
      }
      if (how == "slow") {
        sleep_ms(d.value("slow_ms", 2000));
      }
    }
    const json content = {{"key", key}, {"attempt", attempt}};
    const json reply = {
        {"id", "chatcmpl-" + key},
        {"object", "chat.completion"},
        {"model", "served/" + body.value("model", std::string("?"))},
        {"choices", json::array({{{"index", 0},
                                  {"message", {{"role", "assistant"}, {"content", content.dump()}}},
                                  {"finish_reason", d.value("finish_reason", "stop")}}})},
        {"usage", {{"prompt_tokens", 100 + attempt}, {"completion_tokens", 7}}}};
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++ok_[key];
    }
    res.set_content(reply.dump(), "application/json");
  }

  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> concurrent_{0}, max_concurrent_{0}, total_{0};
  mutable std::mutex mutex_;
  std::map<std::string, int> attempts_, ok_;
  std::map<std::string, json> bodies_;
  std::map<std::string, std::string> raw_bodies_;
  std::map<std::string, std::multimap<std::string, std::string>> headers_;
};

// Accepts, reads the request, closes without a byte of reply ("Empty reply from server").
class ClosingServer {
 public:
  ClosingServer() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof addr;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), len) != 0 || ::listen(fd_, 16) != 0)
      throw std::runtime_error("ClosingServer: bind/listen failed");
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] { serve(); });
  }
  ~ClosingServer() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
  }
  std::string base_url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  int accepted() const { return accepted_; }

 private:
  void serve() {
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) continue;
      ++accepted_;
      char buf[4096];
      pollfd q{c, POLLIN, 0};
      if (::poll(&q, 1, 500) > 0) (void)::recv(c, buf, sizeof buf, 0);
      ::close(c);
    }
  }
  int fd_ = -1;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<int> accepted_{0};
};

// ---- Helpers -------------------------------------------------------------------------------
ClientConfig quick_config(std::vector<std::string> urls) {
  ClientConfig c;
  c.base_urls = std::move(urls);
  c.model = "qwen3-vl-test";
  c.connect_timeout_s = 1;
  c.total_timeout_s = 3;
  c.max_retries = 3;
  c.backoff_base_s = 0.01;
  c.backoff_cap_s = 0.05;
  c.max_tokens = 256;
  c.seed = 7;
  c.backoff_seed = 3;
  return c;
}

Request scripted(const json& directive) {
  Request r;
  r.caller_id = directive.value("key", "");
  r.parts = {text_part(directive.dump()), text_part("Describe the scene.")};
  return r;
}

json content_of(const Result& r) { return json::parse(r.content); }

class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) { ::setenv(name, value, 1); }
  ~ScopedEnv() { ::unsetenv(name_); }

 private:
  const char* name_;
};

// ---- Tests ---------------------------------------------------------------------------------
TEST(VlmClient, SendsTheSpecBodyAndReadsTheReply) {
  FakeVlmServer server;
  const ScopedEnv env("COVLM_TEST_VLM_KEY", "sk-test-0123456789");
  ClientConfig config = quick_config({server.base_url()});
  config.api_key_env = "COVLM_TEST_VLM_KEY";
  VlmClient client(config);

  Request a = scripted({{"key", "a"}});
  a.parts.insert(a.parts.begin() + 1, image_part("RUdPLUZST05U"));  // bare base64
  a.parts.insert(a.parts.begin() + 2, text_part("Image 2: roadside camera."));
  a.parts.insert(a.parts.begin() + 3, image_part("data:image/jpeg;base64,Uk9BRFNJREU="));
  a.schema_json =
      R"({"type":"object","properties":{"scene":{"type":"string"}},"required":["scene"]})";
  a.schema_name = "l2_scene";
  a.seed = 1234;
  a.max_tokens = 99;
  Request b = scripted({{"key", "b"}});

  const auto results = client.run_all({a, b});
  ASSERT_EQ(results.size(), 2u);
  const Result& ra = results[0];
  ASSERT_EQ(ra.status, ResultStatus::Ok) << ra.error;
  EXPECT_EQ(ra.caller_id, "a");
  EXPECT_EQ(content_of(ra)["key"], "a");
  EXPECT_EQ(ra.http_code, 200);
  EXPECT_EQ(ra.finish_reason, "stop");
  EXPECT_EQ(ra.server_model, "served/qwen3-vl-test");
  EXPECT_EQ(ra.prompt_tokens, 101);
  EXPECT_EQ(ra.completion_tokens, 7);
  EXPECT_EQ(ra.attempts, 1);
  EXPECT_EQ(ra.endpoint, server.base_url());
  EXPECT_EQ(ra.error, "");
  EXPECT_GT(ra.elapsed_s, 0);
  EXPECT_EQ(ra.sampling.seed, 1234);
  EXPECT_EQ(ra.sampling.max_tokens, 99);
  EXPECT_EQ(json::parse(ra.raw_body)["id"], "chatcmpl-a");
  EXPECT_EQ(ra.body_sha256, sha256_hex(server.raw_body("a")));

  const json body = server.body("a");
  EXPECT_EQ(body["model"], "qwen3-vl-test");
  EXPECT_EQ(body["temperature"], 0);
  EXPECT_EQ(body["seed"], 1234);
  EXPECT_EQ(body["max_tokens"], 99);
  const json& parts = body["messages"][0]["content"];
  ASSERT_EQ(parts.size(), 5u);
  EXPECT_EQ(parts[1]["image_url"]["url"], "data:image/jpeg;base64,RUdPLUZST05U");
  EXPECT_EQ(parts[2]["text"], "Image 2: roadside camera.");
  EXPECT_EQ(parts[3]["image_url"]["url"], "data:image/jpeg;base64,Uk9BRFNJREU=");
  EXPECT_EQ(body["response_format"]["type"], "json_schema");
  EXPECT_EQ(body["response_format"]["json_schema"]["name"], "l2_scene");
  EXPECT_EQ(body["response_format"]["json_schema"]["strict"], true);
  EXPECT_EQ(body["response_format"]["json_schema"]["schema"], json::parse(a.schema_json));
  EXPECT_EQ(server.header("a", "Authorization"), "Bearer sk-test-0123456789");
  EXPECT_EQ(server.header("a", "Content-Type"), "application/json");

  const json body_b = server.body("b");  // the configuration's defaults, no response_format
  EXPECT_EQ(body_b["seed"], 7);
  EXPECT_EQ(body_b["max_tokens"], 256);
  EXPECT_FALSE(body_b.contains("response_format"));
  EXPECT_EQ(results[1].status, ResultStatus::Ok);
}

TEST(VlmClient, ABodyBuiltAtSubmitIsTheBodySentAndResentOnARetry) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  auto request = [](const std::string& key, int fail_times) {
    Request r = scripted({{"key", key}, {"fail_times", fail_times}, {"status", 503}});
    r.parts.push_back(image_part("data:image/jpeg;base64,RUdPLUZST05U"));
    return r;
  };
  // From another thread, as eval run's workers submit.
  std::thread([&] {
    client.submit(request("now", 1), VlmClient::BuildBody::Now);
    client.submit(request("later", 1));
  }).join();
  std::map<std::string, Result> got;
  client.run_until_done([&](Result&& r) { got[r.caller_id] = std::move(r); });
  ASSERT_EQ(got.size(), 2u);
  for (const std::string key : {"now", "later"}) {
    SCOPED_TRACE(key);
    ASSERT_EQ(got[key].status, ResultStatus::Ok) << got[key].error;
    EXPECT_EQ(got[key].attempts, 2);
    EXPECT_EQ(got[key].body_sha256, sha256_hex(server.raw_body(key)));
    EXPECT_GT(got[key].elapsed_s, 0);
  }
  // The same request either way: only the directive's key differs.
  json now = server.body("now"), later = server.body("later");
  EXPECT_EQ(now["messages"][0]["content"][1], later["messages"][0]["content"][1]);
  EXPECT_EQ(now["messages"][0]["content"][2]["image_url"]["url"], "data:image/jpeg;base64,RUdPLUZST05U");
  now.erase("messages");
  later.erase("messages");
  EXPECT_EQ(now, later);
}

TEST(VlmClient, NoKeyConfiguredMeansNoAuthorizationHeader) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  const auto results = client.run_all({scripted({{"key", "k"}})});
  ASSERT_EQ(results[0].status, ResultStatus::Ok) << results[0].error;
  EXPECT_EQ(server.header("k", "Authorization"), "");
}

TEST(VlmClient, TransientStatusesAreRetriedThenSucceed) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  std::vector<Request> requests;
  const std::vector<int> statuses{429, 500, 502, 503, 504};
  for (int s : statuses)
    requests.push_back(
        scripted({{"key", "s" + std::to_string(s)}, {"fail_times", 2}, {"status", s}}));
  const auto results = client.run_all(requests);
  for (size_t i = 0; i < statuses.size(); ++i) {
    const std::string key = "s" + std::to_string(statuses[i]);
    EXPECT_EQ(results[i].status, ResultStatus::Ok) << key << ": " << results[i].error;
    EXPECT_EQ(results[i].attempts, 3) << key;
    EXPECT_EQ(server.attempts(key), 3) << key;
    EXPECT_EQ(content_of(results[i])["attempt"], 3) << key;
  }
}

TEST(VlmClient, RetriesAreExhaustedIntoAnHttpError) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.max_retries = 2;
  VlmClient client(config);
  const auto r = client.run_all({scripted(
      {{"key", "x"}, {"fail_times", -1}, {"status", 503}, {"message", "engine overloaded"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::HttpError);
  EXPECT_EQ(r.http_code, 503);
  EXPECT_EQ(r.attempts, 3);
  EXPECT_EQ(server.attempts("x"), 3);
  EXPECT_NE(r.error.find("engine overloaded"), std::string::npos) << r.error;
  EXPECT_NE(r.error.find("after 3 attempts"), std::string::npos) << r.error;
}

TEST(VlmClient, RetryAfterIsObeyed) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));  // backoff alone would wait <= 50 ms
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = client.run_all(
      {scripted({{"key", "ra"}, {"fail_times", 1}, {"status", 429}, {"retry_after", "1"}})})[0];
  const double waited =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_EQ(r.attempts, 2);
  EXPECT_GE(waited, 0.95);
  EXPECT_LT(waited, 3.0);
}

TEST(VlmClient, RetryAfterIsCapped) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.retry_after_cap_s = 0.1;
  VlmClient client(config);
  const auto r = client.run_all(
      {scripted({{"key", "cap"}, {"fail_times", 1}, {"status", 503}, {"retry_after", "3600"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_LT(r.elapsed_s, 1.0);
}

TEST(VlmClient, ClientErrorsAreReportedWithoutRetry) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  const std::string context =
      "This model's maximum context length is 32768 tokens. However, you requested 40000 tokens.";
  const auto results = client.run_all({
      scripted({{"key", "flat"},
                {"fail_times", -1},
                {"status", 400},
                {"shape", "flat"},
                {"message", context}}),
      scripted({{"key", "nested"},
                {"fail_times", -1},
                {"status", 400},
                {"shape", "nested"},
                {"message", "At most 2 image(s) may be provided in one request."}}),
      scripted({{"key", "404"},
                {"fail_times", -1},
                {"status", 404},
                {"message", "The model `nope` does not exist."}}),
      scripted({{"key", "422"}, {"fail_times", -1}, {"status", 422}, {"message", "bad schema"}}),
  });
  const std::vector<std::pair<std::string, std::string>> expect{
      {"flat", context},
      {"nested", "At most 2 image(s) may be provided in one request."},
      {"404", "The model `nope` does not exist."},
      {"422", "bad schema"}};
  const std::vector<long> codes{400, 400, 404, 422};
  for (size_t i = 0; i < expect.size(); ++i) {
    const Result& r = results[i];
    EXPECT_EQ(r.status, ResultStatus::HttpError) << expect[i].first;
    EXPECT_EQ(r.http_code, codes[i]);
    EXPECT_EQ(r.attempts, 1) << expect[i].first;
    EXPECT_EQ(server.attempts(expect[i].first), 1) << expect[i].first;
    EXPECT_NE(r.error.find(expect[i].second), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("HTTP " + std::to_string(codes[i])), std::string::npos) << r.error;
    EXPECT_FALSE(r.raw_body.empty());
  }
}

TEST(VlmClient, UnusableTwoHundredsAreRetriedALimitedNumberOfTimes) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.max_retries = 5;
  config.max_bad_response_retries = 2;
  VlmClient client(config);
  const auto results = client.run_all({
      scripted({{"key", "bad"}, {"fail_times", -1}, {"fail_with", "malformed"}}),
      scripted({{"key", "once"}, {"fail_times", 1}, {"fail_with", "malformed"}}),
      scripted({{"key", "empty"}, {"fail_times", -1}, {"fail_with", "no_choices"}}),
  });
  EXPECT_EQ(results[0].status, ResultStatus::BadResponse);
  EXPECT_EQ(results[0].attempts, 3);
  EXPECT_EQ(server.attempts("bad"), 3);
  EXPECT_NE(results[0].error.find("not valid JSON"), std::string::npos) << results[0].error;
  EXPECT_EQ(results[0].raw_body, R"({"choices": [ {"message": )");
  EXPECT_EQ(results[1].status, ResultStatus::Ok) << results[1].error;
  EXPECT_EQ(results[1].attempts, 2);
  EXPECT_EQ(results[2].status, ResultStatus::BadResponse);
  EXPECT_EQ(results[2].attempts, 3);
  EXPECT_NE(results[2].error.find("no choices"), std::string::npos) << results[2].error;
}

TEST(VlmClient, TruncatedDraftIsAFailureButNotRetried) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  const auto r = client.run_all({scripted({{"key", "len"}, {"finish_reason", "length"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::Truncated);
  EXPECT_EQ(r.finish_reason, "length");
  EXPECT_EQ(r.attempts, 1);
  EXPECT_EQ(server.attempts("len"), 1);
  EXPECT_EQ(content_of(r)["key"], "len");  // kept for the caller to inspect
  EXPECT_NE(r.error.find("max_tokens (256)"), std::string::npos) << r.error;
}

TEST(VlmClient, SlowServerTimesOutAfterRetries) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.total_timeout_s = 0.25;
  config.max_retries = 2;
  VlmClient client(config);
  const auto r = client.run_all({scripted(
      {{"key", "slow"}, {"fail_times", -1}, {"fail_with", "slow"}, {"slow_ms", 1500}})})[0];
  EXPECT_EQ(r.status, ResultStatus::TransportError);
  EXPECT_EQ(r.http_code, 0);
  EXPECT_EQ(r.attempts, 3);
  EXPECT_EQ(server.attempts("slow"), 3);
  EXPECT_NE(r.error.find("Timeout"), std::string::npos) << r.error;
  EXPECT_GE(r.elapsed_s, 0.7);
  EXPECT_LT(r.elapsed_s, 2.0);
}

TEST(VlmClient, SlowOnceThenFastSucceeds) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.total_timeout_s = 0.25;
  VlmClient client(config);
  const auto r = client.run_all(
      {scripted({{"key", "s1"}, {"fail_times", 1}, {"fail_with", "slow"}, {"slow_ms", 1000}})})[0];
  EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_EQ(r.attempts, 2);
}

TEST(VlmClient, DroppedConnectionIsRetried) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  const auto r =
      client.run_all({scripted({{"key", "drop"}, {"fail_times", 1}, {"fail_with", "drop"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_EQ(r.attempts, 2);
  EXPECT_EQ(server.attempts("drop"), 2);
}

TEST(VlmClient, EmptyReplyIsATransportErrorAfterRetries) {
  ClosingServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.max_retries = 2;
  VlmClient client(config);
  const auto r = client.run_all({scripted({{"key", "empty"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::TransportError);
  EXPECT_EQ(r.attempts, 3);
  EXPECT_EQ(server.accepted(), 3);
  EXPECT_NE(r.error.find("Server returned nothing"), std::string::npos) << r.error;
}

TEST(VlmClient, ConnectionRefusedIsATransportErrorAfterRetries) {
  DeadPort dead;
  ClientConfig config = quick_config({dead.base_url()});
  config.max_retries = 2;
  VlmClient client(config);
  const auto r = client.run_all({scripted({{"key", "refused"}})})[0];
  EXPECT_EQ(r.status, ResultStatus::TransportError);
  EXPECT_EQ(r.attempts, 3);
  EXPECT_NE(r.error.find("onnect"), std::string::npos) << r.error;
}

TEST(VlmClient, ApiKeyNeverAppearsInErrorsLogsOrResults) {
  FakeVlmServer server;
  const std::string key = "sk-secret-7f3a9c1e5b";
  const ScopedEnv env("COVLM_TEST_VLM_KEY", key.c_str());
  ClientConfig config = quick_config({server.base_url()});
  config.api_key_env = "COVLM_TEST_VLM_KEY";
  std::vector<std::string> lines;
  config.log = [&](const std::string& line) { lines.push_back(line); };
  VlmClient client(config);
  // The server echoes the Authorization header into its error messages, as some proxies do.
  const auto results = client.run_all({
      scripted({{"key", "retry"}, {"fail_times", 1}, {"fail_with", "echo_auth"}, {"status", 503}}),
      scripted({{"key", "final"}, {"fail_times", -1}, {"fail_with", "echo_auth"}, {"status", 400}}),
  });
  EXPECT_EQ(server.header("final", "Authorization"), "Bearer " + key);  // it was sent
  EXPECT_EQ(results[0].status, ResultStatus::Ok) << results[0].error;
  const Result& r = results[1];
  EXPECT_EQ(r.status, ResultStatus::HttpError);
  EXPECT_NE(r.error.find("rejected Bearer <redacted>"), std::string::npos) << r.error;
  ASSERT_GE(lines.size(), 2u);  // the retry of "retry" and the failure of "final"
  for (const Result& res : results) {
    for (const std::string* s : {&res.error, &res.raw_body, &res.content, &res.endpoint})
      EXPECT_EQ(s->find(key), std::string::npos) << *s;
  }
  for (const auto& line : lines) EXPECT_EQ(line.find(key), std::string::npos) << line;
  bool saw_echo = false;
  for (const auto& line : lines)
    saw_echo |= line.find("rejected Bearer <redacted>") != std::string::npos;
  EXPECT_TRUE(saw_echo);
}

TEST(VlmClient, MissingKeyVariableStopsTheClient) {
  ::unsetenv("COVLM_TEST_VLM_KEY_UNSET");
  ClientConfig config = quick_config({"http://127.0.0.1:9"});
  config.api_key_env = "COVLM_TEST_VLM_KEY_UNSET";
  try {
    VlmClient client(config);
    FAIL() << "expected a throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("COVLM_TEST_VLM_KEY_UNSET"), std::string::npos);
  }
}

TEST(VlmClient, BadConfigurationAndRequestsAreRejected) {
  ClientConfig no_model = quick_config({"http://127.0.0.1:9"});
  no_model.model = "";
  EXPECT_THROW(VlmClient{no_model}, std::invalid_argument);
  EXPECT_THROW(VlmClient{quick_config({})}, std::invalid_argument);
  EXPECT_THROW(VlmClient{quick_config({"127.0.0.1:8000"})}, std::invalid_argument);
  VlmClient client(quick_config({"http://127.0.0.1:9"}));
  Request r = scripted({{"key", "x"}});
  r.schema_json = "[not a schema";
  EXPECT_THROW(client.submit(r), std::invalid_argument);
  EXPECT_EQ(client.pending(), 0u);
}

TEST(VlmClient, InFlightCapIsRespected) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.max_in_flight = 4;
  VlmClient client(config);
  std::vector<Request> requests;
  for (int i = 0; i < 20; ++i)
    requests.push_back(scripted({{"key", "c" + std::to_string(i)}, {"delay_ms", 100}}));
  const auto results = client.run_all(requests);
  for (const auto& r : results) EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_EQ(server.max_concurrent(), 4);
}

TEST(VlmClient, LeastInFlightSpreadsLoadWithinPerEndpointCaps) {
  FakeVlmServer a, b;
  ClientConfig config = quick_config({a.base_url(), b.base_url()});
  config.max_in_flight = 6;
  config.max_in_flight_per_endpoint = 3;
  VlmClient client(config);
  std::vector<Request> requests;
  for (int i = 0; i < 36; ++i)
    requests.push_back(scripted({{"key", "l" + std::to_string(i)}, {"delay_ms", 40}}));
  const auto results = client.run_all(requests);
  for (const auto& r : results) EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
  EXPECT_LE(a.max_concurrent(), 3);
  EXPECT_LE(b.max_concurrent(), 3);
  EXPECT_GE(a.total(), 12);
  EXPECT_GE(b.total(), 12);
  EXPECT_EQ(a.total() + b.total(), 36);
  const auto stats = client.endpoint_stats();
  ASSERT_EQ(stats.size(), 2u);
  EXPECT_EQ(stats[0].attempts, a.total());
  EXPECT_EQ(stats[1].attempts, b.total());
}

TEST(VlmClient, TiesGoToTheFirstEndpoint) {
  FakeVlmServer a, b;
  ClientConfig config = quick_config({a.base_url(), b.base_url()});
  config.max_in_flight = 1;  // one at a time: both endpoints always tie at zero in flight
  VlmClient client(config);
  std::vector<Request> requests;
  for (int i = 0; i < 5; ++i) requests.push_back(scripted({{"key", "t" + std::to_string(i)}}));
  client.run_all(requests);
  EXPECT_EQ(a.total(), 5);
  EXPECT_EQ(b.total(), 0);
}

TEST(VlmClient, DeadEndpointLosesNoRequests) {
  DeadPort dead;
  FakeVlmServer alive;
  ClientConfig config = quick_config({dead.base_url(), alive.base_url()});
  config.max_in_flight = 8;
  config.max_in_flight_per_endpoint = 4;
  config.max_retries = 2;
  VlmClient client(config);
  std::vector<Request> requests;
  for (int i = 0; i < 60; ++i)
    requests.push_back(scripted({{"key", "d" + std::to_string(i)}, {"delay_ms", 10}}));
  const auto results = client.run_all(requests);
  for (size_t i = 0; i < results.size(); ++i) {
    EXPECT_EQ(results[i].status, ResultStatus::Ok) << results[i].error;
    EXPECT_EQ(results[i].endpoint, alive.base_url());
    EXPECT_LE(results[i].attempts, 2);
    EXPECT_EQ(alive.attempts("d" + std::to_string(i)), 1);  // never sent twice to a live server
  }
  const auto stats = client.endpoint_stats();
  EXPECT_GE(stats[0].attempts, 1);
  EXPECT_EQ(stats[0].failures, stats[0].attempts);
  EXPECT_EQ(stats[1].attempts, 60);
}

TEST(VlmClient, EveryEndpointFailingGivesUpWithinTheBoundAndSaysWhy) {
  DeadPort dead;
  ClientConfig config = quick_config({dead.base_url()});
  config.max_retries = 1000;
  config.backoff_base_s = 0.2;
  config.cooldown_cap_s = 0.3;
  config.give_up_after_s = 1.0;
  std::vector<std::string> lines;
  config.log = [&](const std::string& line) { lines.push_back(line); };
  VlmClient client(config);
  std::vector<Request> requests;
  for (int i = 0; i < 30; ++i) requests.push_back(scripted({{"key", "g" + std::to_string(i)}}));
  const auto t0 = std::chrono::steady_clock::now();
  const auto results = client.run_all(requests);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(took, 0.9);
  EXPECT_LT(took, 2.0);
  for (const auto& r : results) {
    EXPECT_EQ(r.status, ResultStatus::GaveUp);
    EXPECT_NE(r.error.find("no HTTP answer from " + dead.base_url()), std::string::npos) << r.error;
  }
  EXPECT_NE(client.gave_up().find("last errors: no HTTP answer from " + dead.base_url()), std::string::npos) << client.gave_up();
  // The breaker let one probe at a time through: far fewer attempts than requests x retries.
  EXPECT_LT(client.endpoint_stats()[0].attempts, 40);
  // Said once, not once per request; each retry states the wait it really had.
  int giving_up = 0, waited = 0;
  for (const auto& l : lines) {
    giving_up += l.find("giving up") != std::string::npos;
    waited += l.find("after waiting") != std::string::npos;
  }
  EXPECT_EQ(giving_up, 1);
  EXPECT_GT(waited, 0);
  // Later requests are answered at once, unsent.
  EXPECT_EQ(client.run_all({scripted({{"key", "late"}})})[0].status, ResultStatus::GaveUp);
}

TEST(VlmClient, ExtraBodyFieldsAndUserAgentAreSent) {
  FakeVlmServer server;
  ClientConfig config = quick_config({server.base_url()});
  config.extra_body = R"({"repetition_penalty": 1.05, "max_tokens": 99})";
  Sampling s;
  s.model = "m";
  s.max_tokens = 10;
  s.extra_body = config.extra_body;
  Request r = scripted({{"key", "x"}});
  const json body = json::parse(build_chat_body(s, r));
  EXPECT_EQ(body["repetition_penalty"], 1.05);
  EXPECT_EQ(body["max_tokens"], 99);  // the extra body has the last word, except on model and messages
  EXPECT_EQ(body["model"], "m");
  for (const char* bad : {R"({"model": "x"})", R"({"messages": []})", "[]", "nope"}) {
    config.extra_body = bad;
    EXPECT_THROW(VlmClient{config}, std::invalid_argument) << bad;
  }
}

TEST(VlmClient, TwoHundredRequestsCompleteExactlyOnce) {
  FakeVlmServer a, b;
  ClientConfig config = quick_config({a.base_url(), b.base_url()});
  config.max_in_flight = 16;
  VlmClient client(config);
  std::map<Ticket, std::string> submitted;
  for (int i = 0; i < 150; ++i) {
    const std::string key = "n" + std::to_string(i);
    submitted[client.submit(scripted({{"key", key}}))] = key;
  }
  std::map<Ticket, int> delivered;
  int follow_ups = 0;
  client.run_until_done([&](Result&& r) {
    ++delivered[r.ticket];
    EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
    EXPECT_EQ(r.caller_id, submitted.at(r.ticket));
    EXPECT_EQ(content_of(r)["key"], submitted.at(r.ticket));
    // New work submitted from the callback joins the same run.
    if (follow_ups < 50) {
      const std::string key = "n" + std::to_string(150 + follow_ups++);
      submitted[client.submit(scripted({{"key", key}}))] = key;
    }
  });
  EXPECT_EQ(submitted.size(), 200u);
  EXPECT_EQ(delivered.size(), 200u);
  for (const auto& [ticket, times] : delivered) EXPECT_EQ(times, 1) << ticket;
  for (const auto& [ticket, key] : submitted)
    EXPECT_EQ(a.attempts(key) + b.attempts(key), 1) << key;
  EXPECT_EQ(a.total() + b.total(), 200);
  EXPECT_EQ(client.pending(), 0u);
}

TEST(VlmClient, SubmitFromAnotherThreadWakesThePoller) {
  FakeVlmServer server;
  VlmClient client(quick_config({server.base_url()}));
  std::thread producer([&] {
    for (int i = 0; i < 10; ++i) {
      client.submit(scripted({{"key", "p" + std::to_string(i)}}));
      std::this_thread::sleep_for(5ms);
    }
  });
  int got = 0;
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (got < 10 && std::chrono::steady_clock::now() < deadline)
    for (const Result& r : client.poll(1000)) got += r.status == ResultStatus::Ok;
  producer.join();
  EXPECT_EQ(got, 10);
}

}  // namespace
}  // namespace covlm::vlm
