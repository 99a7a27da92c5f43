// The drafting tests' loopback model: a real HTTP server on 127.0.0.1 that plays a model
// (answers in the form each question asks, corrects itself when the retry prompt quotes the
// recomputed answer) and is told per test how to misbehave; a rule-stage work database copied
// fresh per test; and covlm run as a child process.
// The project headers (Eigen among them) come before httplib: its <resolv.h> defines a macro
// `_res` that Eigen uses as a parameter name.
#pragma once

#include "covlm/test_paths.h"
#include "builder/build.h"
#include "builder/drafts/drafting.h"
#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"
#include "db/work_db.h"
#include "tests/fixtures.h"
#include "tests/loopback_answers.h"
#include "tests/loopback_listen.h"

#include <httplib.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace covlm::testing {
namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;

// What the model-playing server sees of one request.
struct Seen {
  std::string schema;  // response_format.json_schema.name
  std::string text;    // all text parts, joined
  std::string auth;    // Authorization header
  std::string body_sha256;  // of the whole body: the same request, images included
  std::string user_agent;
  json params;         // the body without its messages
  std::vector<std::string> images;  // SHA-256 of each image's decoded bytes, in order
  size_t body_bytes = 0;  // size of the whole request body
  int n = 0;           // 1-based arrival number
};

struct Reply {
  int status = 200;
  std::string body;  // full HTTP body; empty: a chat completion around `content`
  std::string content;
  std::string finish_reason = "stop";
  bool drop = false;  // close the connection without answering
  int delay_ms = 0;   // answer this much later
  // A server that hangs: the status line and headers, then nothing for this long, then the
  // connection closes; or a first piece of the body, then the same.
  int stall_after_headers_ms = 0;
  int stall_mid_body_ms = 0;
  bool stream = false;  // the answer as server-sent events (text/event-stream), as a streaming server sends it
};

// An answer that passes every check (tests/loopback_answers.h).
inline std::string good_content(const Seen& s) { return loopback_answer(s.schema, s.text); }

class ModelServer {
 public:
  using Script = std::function<Reply(const Seen&)>;
  explicit ModelServer(Script script = {}) : script_(std::move(script)) {
    server_.new_task_queue = [] { return new httplib::ThreadPool(16); };
    server_.set_tcp_nodelay(true);
    server_.Post("/v1/chat/completions", [this](const httplib::Request& req, httplib::Response& res) { handle(req, res); });
    server_.Get("/v1/models", [this](const httplib::Request&, httplib::Response& res) {
      ++model_lists_;
      json data = json::array();
      for (const auto& m : served_) data.push_back({{"id", m}, {"object", "model"}, {"owned_by", "loopback"}});
      res.set_content(json{{"object", "list"}, {"data", data}}.dump(), "application/json");
    });
    port_ = bind_loopback(server_);
    if (port_ <= 0) throw std::runtime_error("ModelServer: cannot listen on 127.0.0.1");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(1ms);
  }
  ~ModelServer() {
    stopping_ = true;  // a stalling handler wakes up and lets the pool shut down
    server_.stop();
    thread_.join();
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  int requests() const { return n_; }
  int model_lists() const { return model_lists_; }
  // The names GET /v1/models lists (set before the run).
  void set_served(std::vector<std::string> names) { served_ = std::move(names); }
  std::vector<Seen> seen() const {
    std::lock_guard<std::mutex> l(m_);
    return seen_;
  }
  void set_script(Script s) {
    std::lock_guard<std::mutex> l(m_);
    script_ = std::move(s);
  }

 private:
  void handle(const httplib::Request& req, httplib::Response& res) {
    Seen s;
    s.n = ++n_;
    const json body = json::parse(req.body, nullptr, false);
    if (body.is_object()) {
      // Requests without response_format (covlm eval run's) have no schema name.
      if (const auto rf = body.find("response_format"); rf != body.end() && rf->contains("json_schema"))
        s.schema = (*rf)["json_schema"].value("name", "");
      for (const auto& p : body["messages"][0]["content"])
        if (p.value("type", "") == "text") {
          s.text += p.value("text", "") + "\n";
        } else if (p.value("type", "") == "image_url") {
          const std::string url = p["image_url"].value("url", "");
          const auto bytes = vlm::base64_decode(url.substr(url.find(',') + 1));
          s.images.push_back(bytes ? sha256_hex(*bytes) : "undecodable");
        }
    }
    s.auth = req.get_header_value("Authorization");
    s.user_agent = req.get_header_value("User-Agent");
    if (body.is_object()) {
      s.params = body;
      s.params.erase("messages");
    }
    s.body_sha256 = sha256_hex(req.body);
    s.body_bytes = req.body.size();
    Script script;
    {
      std::lock_guard<std::mutex> l(m_);
      seen_.push_back(s);
      script = script_;
    }
    Reply r = script ? script(s) : Reply{};
    if (r.delay_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(r.delay_ms));
    if (r.stall_after_headers_ms > 0 || r.stall_mid_body_ms > 0) {
      const bool headers_only = r.stall_after_headers_ms > 0;
      const int ms = headers_only ? r.stall_after_headers_ms : r.stall_mid_body_ms;
      const std::string piece = R"({"id":"x","object":"chat.completion","choices":[{"index":0,"message":{"content":")";
      res.set_content_provider(piece.size() * 10, "application/json",
                               [this, piece, headers_only, ms](size_t, size_t, httplib::DataSink& sink) {
                                 if (!headers_only) sink.write(piece.data(), piece.size());
                                 const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
                                 while (!stopping_ && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(5ms);
                                 return false;
                               });
      return;
    }
    if (r.drop) {
      // Promise a long body, send a piece, give up: the connection closes mid-response.
      const std::string piece = R"({"choices":[{"message":{"content":")";
      res.set_content_provider(piece.size() * 10, "application/json", [piece](size_t, size_t, httplib::DataSink& sink) {
        sink.write(piece.data(), piece.size());
        return false;
      });
      return;
    }
    if (r.body.empty()) {
      if (r.content.empty()) r.content = good_content(s);
      r.body = json{{"id", "x"},
                    {"object", "chat.completion"},
                    {"model", "served-qwen3-vl"},
                    {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", r.content}}},
                                  {"finish_reason", r.finish_reason}}}},
                    {"usage", {{"prompt_tokens", 900}, {"completion_tokens", 60}}}}
                   .dump();
    }
    res.status = r.status;
    if (r.stream) {
      const json chunk = {{"id", "x"}, {"object", "chat.completion.chunk"}, {"model", "served-qwen3-vl"},
                          {"choices", {{{"index", 0}, {"delta", {{"content", r.content}}}, {"finish_reason", r.finish_reason}}}}};
      res.set_content("data: " + chunk.dump() + "\n\ndata: [DONE]\n\n", "text/event-stream");
      return;
    }
    res.set_content(r.body, "application/json");
  }

  Script script_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<int> n_{0}, model_lists_{0};
  std::atomic<bool> stopping_{false};
  std::vector<std::string> served_{"Qwen/Qwen3-VL-32B-Instruct", "m"};
  mutable std::mutex m_;
  std::vector<Seen> seen_;
};

inline synth::SynthOptions small_tree() {
  synth::SynthOptions o;
  o.seed = 11;
  o.sequences = 2;
  o.frames = 40;
  o.width = 640;
  o.height = 384;
  o.images = synth::ImageMode::KeyFrames;
  return o;
}

// A work database with the rule stages built, copied fresh for each test.
inline fs::path rule_db(const std::string& name) {
  static fs::path built;
  const fs::path tree = testing::generated_tree("drafting", small_tree()) / "V2X-Seq-SPD";
  if (built.empty()) {
    built = testing::temp_dir("drafting-rules") / "rules.db";
    BuildOptions b;
    b.spd_root = tree;
    b.work_db = built;
    b.log = nullptr;
    run_build(b);
  }
  const fs::path out = testing::temp_dir("drafting-" + name) / "work.db";
  fs::copy_file(built, out);
  return out;
}

inline fs::path tree_root() { return testing::generated_tree("drafting", small_tree()) / "V2X-Seq-SPD"; }

inline DraftOptions http_options(const fs::path& db, const ModelServer& server) {
  DraftOptions d;
  d.spd_root = tree_root();
  d.work_db = db;
  d.drafter = "http";
  d.client.base_urls = {server.url()};
  d.client.model = "Qwen/Qwen3-VL-32B-Instruct";
  d.client.max_in_flight = 8;
  d.client.backoff_base_s = 0.01;
  d.client.backoff_cap_s = 0.05;
  d.client.total_timeout_s = 10;
  d.image_pixel_budget = 128 * 1024;
  d.log = nullptr;
  return d;
}

inline int64_t count(db::WorkDb& w, const std::string& sql) {
  db::Statement s(w.conn(), sql);
  return s.step() ? s.int64(0) : -1;
}


inline std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// covlm build as a child process; returns its exit status. Output goes to `log`.
inline pid_t spawn_covlm(const std::vector<std::string>& args, const fs::path& log, const std::string& env_key = "") {
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    if (!env_key.empty()) setenv("COVLM_TEST_API_KEY", env_key.c_str(), 1);
    std::vector<char*> argv{const_cast<char*>(COVLM_BINARY)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(COVLM_BINARY, argv.data());
    _exit(127);
  }
  return pid;
}

inline int wait_exit(pid_t pid) {
  int st = 0;
  waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}


}  // namespace covlm::testing
