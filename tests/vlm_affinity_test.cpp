// Prefix affinity: the bounded key table and the choice of endpoint on their own, then the
// client against several real loopback servers (one of which dies holding keys).
#include <gtest/gtest.h>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "builder/vlm/affinity.h"
#include "builder/vlm/client.h"
#include "tests/loopback_listen.h"

namespace covlm::vlm {
namespace {
using nlohmann::json;
using namespace std::chrono_literals;

TEST(AffinityTable, RemembersTheLastHomeAndCountsPrefillsPerEndpoint) {
  AffinityTable t(3, 16);
  EXPECT_EQ(t.home("frame-a"), -1);
  EXPECT_FALSE(t.started("frame-a", 1));  // cold: a prefill on endpoint 1
  EXPECT_EQ(t.home("frame-a"), 1);
  EXPECT_TRUE(t.started("frame-a", 1));   // warm
  EXPECT_FALSE(t.started("frame-a", 2));  // moved: a prefill there too
  EXPECT_EQ(t.home("frame-a"), 2);
  EXPECT_TRUE(t.started("frame-a", 1));   // endpoint 1 still holds it
  EXPECT_EQ(t.home("frame-a"), 1);
  EXPECT_EQ(t.requests(), (std::vector<int64_t>{0, 3, 1}));
  EXPECT_EQ(t.prefills(), (std::vector<int64_t>{0, 1, 1}));
  // No key: neither remembered nor counted.
  EXPECT_FALSE(t.started("", 0));
  EXPECT_EQ(t.home(""), -1);
  EXPECT_EQ(t.requests()[0], 0);
}

TEST(AffinityTable, MemoryIsBoundedByForgettingTheLeastRecentlyUsedKey) {
  AffinityTable t(2, 3);
  t.started("a", 0);
  t.started("b", 1);
  t.started("c", 0);
  t.started("a", 0);  // a is now the most recent
  t.started("d", 1);  // forgets b
  EXPECT_EQ(t.size(), 3u);
  EXPECT_EQ(t.home("b"), -1);
  EXPECT_EQ(t.home("a"), 0);
  EXPECT_EQ(t.home("c"), 0);
  EXPECT_EQ(t.home("d"), 1);
  EXPECT_FALSE(t.started("b", 1));  // forgotten: counted as a prefill again
  for (int i = 0; i < 1000; ++i) t.started("k" + std::to_string(i), i % 2);
  EXPECT_EQ(t.size(), 3u);
  EXPECT_THROW(AffinityTable(2, 0), std::invalid_argument);
}

TEST(AffinityTable, PrefixReportGivesRequestsPrefillsAndTheWarmShare) {
  const std::vector<PrefixCounts> c = {{"http://a", 17, 1}, {"http://b", 3, 3}};
  EXPECT_NEAR(warm_share(c), 16.0 / 20.0, 1e-9);
  const std::string s = describe_prefix(c);
  EXPECT_NE(s.find("prefix: 20 requests, 4 image prefills, 80.0 % warm"), std::string::npos) << s;
  EXPECT_NE(s.find("http://a: 17 requests, 1 image prefills, 94.1 % warm"), std::string::npos) << s;
  EXPECT_EQ(describe_prefix({{"http://a", 0, 0}}), "");
  EXPECT_EQ(warm_share({}), 0.0);
}

TEST(AffinityChoice, TheHomeWinsWhileHealthyWithRoomElseTheLeastLoaded) {
  EndpointPool pool({"http://127.0.0.1:1", "http://127.0.0.1:2", "http://127.0.0.1:3"}, 2);
  AffinityTable t(3, 8);
  const auto now = Clock::now();
  t.started("f", 2);
  pool.started(2);  // the home is busier than the others...
  EXPECT_EQ(pick_with_affinity(pool, &t, "f", {}, now), 2);  // ...and still chosen
  EXPECT_EQ(pick_with_affinity(pool, nullptr, "f", {}, now), 0);  // off: least loaded
  EXPECT_EQ(pick_with_affinity(pool, &t, "unknown", {}, now), 0);
  pool.started(2);  // at its cap of 2
  EXPECT_EQ(pick_with_affinity(pool, &t, "f", {}, now), 0);
  pool.succeeded(2);
  // A request that failed at its home goes elsewhere (the pool's spread).
  EXPECT_EQ(pick_with_affinity(pool, &t, "f", {0, 0, 1}, now), 0);
  // A home whose breaker is open (cooling down, then on probation) is not used.
  pool.failed(2, now, 60.0, "HTTP 503");
  EXPECT_EQ(pick_with_affinity(pool, &t, "f", {}, now), 0);
  EXPECT_FALSE(pool.can_take(2, {}, now + std::chrono::seconds(61)));  // probation
  EXPECT_FALSE(pool.can_take(7, {}, now));
}

// ---- Several loopback servers ------------------------------------------------------------------
// Answers after delay_ms; counts the requests of each affinity group (named in the first text
// part) and the answers it sent for each request.
class GroupServer {
 public:
  explicit GroupServer(int delay_ms) : delay_ms_(delay_ms) {
    server_.new_task_queue = [] { return new httplib::ThreadPool(32); };
    server_.set_tcp_nodelay(true);
    server_.Post("/v1/chat/completions", [this](const httplib::Request& req, httplib::Response& res) {
      const json body = json::parse(req.body);
      const json d = json::parse(body["messages"][0]["content"][0]["text"].get<std::string>());
      {
        std::lock_guard<std::mutex> l(m_);
        ++groups_[d["group"].get<std::string>()];
      }
      const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(delay_ms_);
      while (!stopping_ && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(2ms);
      if (stopping_) {
        res.status = 503;  // dying: whatever the client sees, it is no answer
        return;
      }
      {
        std::lock_guard<std::mutex> l(m_);
        ++answered_[d["name"].get<std::string>()];
      }
      res.set_content(json{{"model", "m"},
                           {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", "ok"}}},
                                         {"finish_reason", "stop"}}}}}
                          .dump(),
                      "application/json");
    });
    port_ = testing::bind_loopback(server_);
    if (port_ <= 0) throw std::runtime_error("GroupServer: listen failed");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(1ms);
  }
  ~GroupServer() { stop(); }
  void stop() {
    if (!thread_.joinable()) return;
    stopping_ = true;
    server_.stop();
    thread_.join();
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  std::map<std::string, int> groups() const {
    std::lock_guard<std::mutex> l(m_);
    return groups_;
  }
  std::map<std::string, int> answered() const {
    std::lock_guard<std::mutex> l(m_);
    return answered_;
  }

 private:
  int delay_ms_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  mutable std::mutex m_;
  std::map<std::string, int> groups_, answered_;
};

ClientConfig several(const std::vector<std::unique_ptr<GroupServer>>& servers, int in_flight) {
  ClientConfig c;
  c.base_urls.clear();
  for (const auto& s : servers) c.base_urls.push_back(s->url());
  c.model = "m";
  c.max_in_flight = in_flight;
  c.connect_timeout_s = 1;
  c.total_timeout_s = 5;
  c.backoff_base_s = 0.01;
  c.backoff_cap_s = 0.05;
  c.cooldown_cap_s = 0.5;
  return c;
}

Request grouped(const std::string& group, const std::string& name) {
  Request r;
  r.caller_id = name;
  r.affinity_key = group;
  r.parts = {text_part(json{{"group", group}, {"name", name}}.dump())};
  return r;
}

// Which servers saw each group.
std::map<std::string, std::set<size_t>> servers_of_groups(const std::vector<std::unique_ptr<GroupServer>>& servers) {
  std::map<std::string, std::set<size_t>> out;
  for (size_t i = 0; i < servers.size(); ++i)
    for (const auto& [g, n] : servers[i]->groups()) out[g].insert(i);
  return out;
}

TEST(VlmAffinity, EachGroupIsServedByOneServerAndTheReportSaysSo) {
  std::vector<std::unique_ptr<GroupServer>> servers;
  for (int i = 0; i < 4; ++i) servers.push_back(std::make_unique<GroupServer>(20));
  for (const bool affinity : {true, false}) {
    ClientConfig c = several(servers, 16);
    c.prefix_affinity = affinity;
    VlmClient client(c);
    std::vector<Request> requests;
    for (int g = 0; g < 12; ++g)
      for (int k = 0; k < 8; ++k)
        requests.push_back(grouped((affinity ? "on-" : "off-") + std::to_string(g), std::to_string(g) + "/" + std::to_string(k) + (affinity ? "on" : "off")));
    for (const auto& r : client.run_all(requests)) EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
    const auto prefix = client.prefix_counts();
    ASSERT_EQ(prefix.size(), 4u);
    int64_t requests_total = 0, prefills = 0;
    for (const auto& p : prefix) {
      requests_total += p.requests;
      prefills += p.prefills;
    }
    EXPECT_EQ(requests_total, 96);
    int spread = 0;
    for (const auto& [g, where] : servers_of_groups(servers))
      if (g.rfind(affinity ? "on-" : "off-", 0) == 0) spread += static_cast<int>(where.size());
    EXPECT_EQ(prefills, spread);  // the client's prefills are the (group, server) pairs the servers saw
    if (affinity) {
      EXPECT_EQ(prefills, 12);  // one server per group
      EXPECT_NEAR(warm_share(prefix), 84.0 / 96.0, 1e-9);
    } else {
      EXPECT_GT(prefills, 12);  // least-loaded spreads a group over several servers
    }
    int used = 0;
    for (const auto& p : prefix) used += p.requests > 0;
    EXPECT_GE(used, 3) << "the groups' homes are spread over the servers";
  }
}

TEST(VlmAffinity, AServerThatDiesHoldingKeysLosesNothingAndItsKeysMove) {
  std::vector<std::unique_ptr<GroupServer>> servers;
  for (int i = 0; i < 3; ++i) servers.push_back(std::make_unique<GroupServer>(150));
  ClientConfig c = several(servers, 12);
  c.max_retries = 6;
  VlmClient client(c);
  std::map<Ticket, std::string> names;
  for (int g = 0; g < 6; ++g) {
    const Request r = grouped("g" + std::to_string(g), "first-" + std::to_string(g));
    names[client.submit(r)] = r.caller_id;
  }
  // Each group's home is set by its first request; then a wave of the groups' other requests,
  // and the first server dies while they are in flight.
  std::map<std::string, int> delivered;
  auto take = [&](std::vector<Result> rs) {
    for (auto& r : rs) {
      EXPECT_EQ(r.status, ResultStatus::Ok) << r.caller_id << ": " << r.error;
      ++delivered[r.caller_id];
    }
  };
  while (client.pending() > 0) take(client.poll(50));
  const auto homes = servers_of_groups(servers);
  std::set<std::string> on_first;
  for (const auto& [g, where] : homes)
    if (where.count(0)) on_first.insert(g);
  ASSERT_FALSE(on_first.empty()) << "least-loaded spreads six new groups over three servers";
  for (int g = 0; g < 6; ++g)
    for (int k = 0; k < 4; ++k) {
      const Request r = grouped("g" + std::to_string(g), "more-" + std::to_string(g) + "-" + std::to_string(k));
      names[client.submit(r)] = r.caller_id;
    }
  for (int i = 0; i < 3; ++i) take(client.poll(10));  // under way
  servers[0]->stop();
  while (client.pending() > 0) take(client.poll(50));
  // Then the same groups once more: the dead server's keys have a new home, one per key.
  std::vector<Request> last;
  for (int g = 0; g < 6; ++g)
    for (int k = 0; k < 3; ++k) last.push_back(grouped("g" + std::to_string(g), "last-" + std::to_string(g) + "-" + std::to_string(k)));
  std::map<std::string, std::set<int>> last_servers;
  for (const auto& r : client.run_all(last)) {
    EXPECT_EQ(r.status, ResultStatus::Ok) << r.error;
    ++delivered[r.caller_id];
    const std::string g = "g" + r.caller_id.substr(5, r.caller_id.find('-', 5) - 5);
    last_servers[g].insert(r.endpoint == servers[1]->url() ? 1 : r.endpoint == servers[2]->url() ? 2 : 0);
  }
  EXPECT_EQ(delivered.size(), 6u + 24u + 18u);
  for (const auto& [name, n] : delivered) EXPECT_EQ(n, 1) << name << " delivered more than once";
  // The live servers answered each request at most once between them (the dead one may have
  // answered a request whose reply it never got out), and every request was answered.
  std::map<std::string, int> live, any = servers[0]->answered();
  for (size_t i : {1u, 2u})
    for (const auto& [name, n] : servers[i]->answered()) {
      live[name] += n;
      any[name] += n;
    }
  for (const auto& [name, n] : live) EXPECT_EQ(n, 1) << name << " answered twice by the live servers";
  EXPECT_EQ(any.size(), 48u);
  for (const auto& [g, where] : last_servers) {
    EXPECT_EQ(where.size(), 1u) << g << ": one new home";
    EXPECT_EQ(where.count(0), 0u) << g << ": never the dead server";
  }
}

}  // namespace
}  // namespace covlm::vlm
