// Benchmark of the client: requests per second and client CPU per request against a
// loopback OpenAI-compatible server that answers at once (1, 8, 32 in flight), throughput at 32
// in flight against one that takes --delay-ms per request, and image encodings against unique
// (image, budget) pairs. One figure per line.
#include <httplib.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "builder/vlm/client.h"
#include "builder/vlm/image_cache.h"
#include "tests/loopback_listen.h"

namespace {
namespace fs = std::filesystem;
namespace vlm = covlm::vlm;
using Clock = std::chrono::steady_clock;

constexpr const char* kModel = "Qwen/Qwen3-VL-32B-Instruct";
constexpr int64_t kBudgetSmall = 262144;
constexpr int64_t kBudgetLarge = 1048576;  // as in docs/vlm-client.md's example

constexpr const char* kSchema =
    R"({"type":"object","properties":{"ego_view":{"type":"string"},)"
    R"("roadside_view":{"type":"string"},"complementary":{"type":"array","items":)"
    R"({"type":"object","properties":{"object":{"type":"string"},)"
    R"("observation":{"type":"string"}},"required":["object","observation"],)"
    R"("additionalProperties":false}}},"required":["ego_view","roadside_view",)"
    R"("complementary"],"additionalProperties":false})";

// ---- The server, in a child process so that its CPU never counts as the client's -----------
std::string canned_reply() {
  using nlohmann::json;
  const json draft = {
      {"ego_view",
       "A four-lane urban road at an intersection; a white sedan (O_1) ahead in the ego lane, "
       "a bus (O_2) stopped at the right curb, two pedestrians waiting at the crosswalk."},
      {"roadside_view",
       "From the pole-mounted camera the intersection is seen from the north-east; a truck "
       "(O_4) approaches from the left arm, occluded from the ego view by the bus."},
      {"complementary",
       json::array({{{"object", "O_4"},
                     {"observation", "truck approaching from the left, hidden behind O_2"}}})}};
  const json choice = {{"index", 0},
                       {"message", {{"role", "assistant"}, {"content", draft.dump()}}},
                       {"finish_reason", "stop"}};
  return json{
      {"id", "chatcmpl-bench"},
      {"object", "chat.completion"},
      {"created", 1700000000},
      {"model", kModel},
      {"choices", json::array({choice})},
      {"usage", {{"prompt_tokens", 1630}, {"completion_tokens", 142}, {"total_tokens", 1772}}}}
      .dump();
}

[[noreturn]] void serve(int port_pipe, int delay_ms) {
  prctl(PR_SET_PDEATHSIG, SIGKILL);  // never outlive the bench, however it ends
  httplib::Server server;
  // Every client connection holds a pool thread while it is kept alive; 32 delayed requests
  // plus the connections of earlier clients still closing must all fit.
  server.new_task_queue = [] { return new httplib::ThreadPool(96); };
  server.set_tcp_nodelay(true);              // else Nagle and delayed ACKs add ~40 ms per answer
  server.set_keep_alive_max_count(1000000);  // a vLLM (uvicorn) connection is not recycled
  server.set_keep_alive_timeout(5);
  const std::string reply = canned_reply();
  auto answer = [&reply](const httplib::Request& req, httplib::Response& res) {
    // A cheap sanity check that the client sends real drafts: images and a strict schema.
    if (req.body.find("\"json_schema\"") == std::string::npos ||
        req.body.find("data:image/jpeg;base64,") == std::string::npos) {
      res.status = 400;
      res.set_content(R"({"object":"error","message":"not a draft request"})", "application/json");
      return;
    }
    // Exactly "application/json" would make httplib brotli-compress every reply (curl asks for
    // any encoding), at more CPU than the rest of the server; vLLM never compresses.
    res.set_content(reply, "application/json; charset=utf-8");
  };
  server.Post("/v1/chat/completions", answer);
  server.Post("/delayed/v1/chat/completions",
              [&answer, delay_ms](const httplib::Request& req, httplib::Response& res) {
                std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
                answer(req, res);
              });
  const int port = covlm::testing::bind_loopback(server);
  if (::write(port_pipe, &port, sizeof port) != static_cast<ssize_t>(sizeof port) || port < 0)
    _exit(1);
  ::close(port_pipe);
  server.listen_after_bind();
  _exit(0);
}

struct ServerProcess {
  pid_t pid = -1;
  int port = -1;
  ~ServerProcess() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
  }
};

// ---- Measurement ---------------------------------------------------------------------------
double cpu_seconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  auto s = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec);
  };
  return s(ru.ru_utime) + s(ru.ru_stime);
}

// The server's CPU, to tell a client ceiling from the loopback server's own.
pid_t g_server_pid = -1;
double server_cpu_seconds() {
  std::FILE* f = std::fopen(("/proc/" + std::to_string(g_server_pid) + "/stat").c_str(), "r");
  if (f == nullptr) return 0;
  unsigned long utime = 0, stime = 0;
  const int got =
      std::fscanf(f, "%*d %*s %*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu", &utime, &stime);
  std::fclose(f);
  return got == 2 ? static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK))
                  : 0;
}

struct RunStats {
  int requests = 0;
  int failed = 0;
  int retries = 0;
  double wall_s = 0;
  double cpu_s = 0;
  double server_cpu_s = 0;
  std::string first_error;
  std::vector<double> latency_s;  // of each request's last attempt
  double rps() const { return requests / wall_s; }
  double latency_ms(double q) {
    if (latency_s.empty()) return 0;
    std::sort(latency_s.begin(), latency_s.end());
    return 1e3 * latency_s[static_cast<size_t>(q * static_cast<double>(latency_s.size() - 1))];
  }
};

vlm::ClientConfig config_for(const std::string& base_url, int in_flight) {
  vlm::ClientConfig c;
  c.base_urls = {base_url};
  c.model = kModel;
  c.max_in_flight = in_flight;
  c.max_in_flight_per_endpoint = in_flight;  // one endpoint: its cap is the whole cap
  c.connect_timeout_s = 5;
  c.total_timeout_s = 60;
  c.backoff_base_s = 0.05;
  c.backoff_cap_s = 0.5;
  c.max_tokens = 1024;
  return c;
}

void tally(RunStats& s, const vlm::Result& r) {
  s.retries += r.attempts - 1;
  s.latency_s.push_back(r.last_attempt_s);
  if (r.status != vlm::ResultStatus::Ok || r.content.empty() || r.server_model != kModel) {
    if (s.failed++ == 0) s.first_error = r.error.empty() ? "unexpected reply" : r.error;
  }
}

// A few KB of prompt shaped like an L2 request: instructions, then one L1 record per object.
std::string draft_prompt(int i) {
  std::string p =
      "You are annotating one cooperative-perception frame. Image 1 is the ego vehicle's front "
      "camera, image 2 the roadside unit's camera at the same instant. Describe (a) the ego view, "
      "(b) the roadside view and (c) every observation the roadside view adds to the ego view. "
      "Refer to objects only by their neutral tokens O_k. Use only what the images and the "
      "records below support; do not speculate about the future. Answer with one JSON object "
      "that follows the schema.\n\nL1 records (ego frame, metres, radians, m/s):\n";
  char line[200];
  for (int k = 0; k < 36; ++k) {
    const double x = 3.0 + 1.7 * k + 0.01 * (i % 97), y = -12.0 + 0.7 * ((k * 7 + i) % 35);
    std::snprintf(line, sizeof line,
                  "O_%d class=%s source=%s x=%.2f y=%.2f z=-1.42 l=%.2f w=1.85 h=1.52 "
                  "heading=%.3f speed=%.2f parked=%s\n",
                  k + 1, k % 5 == 0 ? "pedestrian" : (k % 7 == 0 ? "truck" : "car"),
                  k % 3 == 0 ? "roadside_only" : "ego+roadside", x, y, 4.2 + 0.05 * (k % 9),
                  0.05 * (k % 13) - 0.3, 0.4 * (k % 11), k % 4 == 0 ? "yes" : "no");
    p += line;
  }
  p += "\nRecorded command: GO_STRAIGHT. Frame " + std::to_string(i) + ".\n";
  return p;
}

vlm::Request draft_request(int i, const vlm::ImageCache::Image& ego,
                           const vlm::ImageCache::Image& road) {
  vlm::Request r;
  r.caller_id = "bench_" + std::to_string(i) + "/L2";
  r.parts = {vlm::text_part("Image 1: ego front camera."), vlm::image_part(vlm::data_url_of(ego)),
             vlm::text_part("Image 2: roadside camera."), vlm::image_part(vlm::data_url_of(road)),
             vlm::text_part(draft_prompt(i))};
  r.schema_json = kSchema;
  r.schema_name = "l2_description";
  return r;
}

RunStats run_batch(const std::string& base_url, int in_flight, int n,
                   const vlm::ImageCache::Image& ego, const vlm::ImageCache::Image& road) {
  std::vector<vlm::Request> requests;
  requests.reserve(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) requests.push_back(draft_request(i, ego, road));
  RunStats s;
  s.requests = n;
  const double cpu0 = cpu_seconds(), server0 = server_cpu_seconds();
  const auto t0 = Clock::now();
  {
    vlm::VlmClient client(config_for(base_url, in_flight));
    for (auto& r : requests) client.submit(std::move(r));
    client.run_until_done([&](vlm::Result&& r) { tally(s, r); });
  }  // the client's teardown (closing its connections) is the client's cost too
  s.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  s.cpu_s = cpu_seconds() - cpu0;
  s.server_cpu_s = server_cpu_seconds() - server0;
  return s;
}

void print_run(const char* label, int in_flight, RunStats& s) {
  std::printf(
      "vlm  %s  in_flight=%d  requests=%d  rps=%.1f  cpu_us_per_request=%.0f  client_cores=%.2f  "
      "latency_ms_p50=%.1f  latency_ms_p99=%.1f  server_cpu_us_per_request=%.0f  failed=%d  "
      "retries=%d\n",
      label, in_flight, s.requests, s.rps(), 1e6 * s.cpu_s / s.requests, s.cpu_s / s.wall_s,
      s.latency_ms(0.5), s.latency_ms(0.99), 1e6 * s.server_cpu_s / s.requests, s.failed,
      s.retries);
  if (s.failed > 0) std::printf("vlm  %s  first_error: %s\n", label, s.first_error.c_str());
  std::fflush(stdout);
}

// 1920x1080 frames with what makes camera JPEGs big: gradients, edges and sensor-like noise.
std::vector<fs::path> write_frames(const fs::path& dir, int count) {
  std::vector<fs::path> paths;
  cv::RNG rng(2026);
  for (int k = 0; k < count; ++k) {
    cv::Mat img(1080, 1920, CV_8UC3);
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x)
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>((x / 8 + 40 * k) % 256),
                                            static_cast<uchar>(y * 255 / 1079),
                                            static_cast<uchar>((x + y + 60 * k) / 12 % 256));
    for (int s = 0; s < 60; ++s) {
      const cv::Point a(rng.uniform(0, 1920), rng.uniform(0, 1080));
      const cv::Scalar colour(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256));
      if (s % 2 == 0)
        cv::rectangle(img, a, a + cv::Point(rng.uniform(20, 300), rng.uniform(20, 200)), colour,
                      -1);
      else
        cv::circle(img, a, rng.uniform(5, 80), colour, 3);
    }
    cv::Mat noise(img.size(), CV_8UC3);
    rng.fill(noise, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(6));
    cv::Mat noisy;
    cv::add(img, noise, noisy, cv::noArray(), CV_8UC3);
    paths.push_back(dir / ("frame_" + std::to_string(k) + ".jpg"));
    if (!cv::imwrite(paths.back().string(), noisy, {cv::IMWRITE_JPEG_QUALITY, 92}))
      throw std::runtime_error("cannot write " + paths.back().string());
  }
  return paths;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"VLM client benchmark against a loopback OpenAI-compatible server"};
  int requests = 3000, delayed_requests = 960, image_requests = 800, delay_ms = 200;
  int64_t pixel_budget = kBudgetLarge;
  bool quick = false;
  app.add_option("--requests", requests, "requests per run against the immediate server");
  app.add_option("--delayed-requests", delayed_requests,
                 "requests against the delayed server (a multiple of 32 fills every wave)");
  app.add_option("--image-requests", image_requests, "requests in the image-encoding run");
  app.add_option("--delay-ms", delay_ms, "the delayed server's time per request");
  app.add_option("--pixel-budget", pixel_budget, "budget of the throughput runs' two images");
  app.add_flag("--quick", quick, "a short run (smoke test)");
  CLI11_PARSE(app, argc, argv);
  if (quick) {
    requests = std::min(requests, 300);
    delayed_requests = std::min(delayed_requests, 320);
    image_requests = std::min(image_requests, 160);
  }
  if (requests < 1 || delayed_requests < 1 || image_requests < 1 || delay_ms < 1 ||
      pixel_budget < vlm::kVisualGrid * vlm::kVisualGrid) {
    std::fprintf(stderr, "error: counts and --delay-ms must be positive, --pixel-budget >= 1024\n");
    return 2;
  }

  // Fork while this process has one thread: a child forked after OpenCV or libcurl start
  // threads would inherit their locks in whatever state they were.
  ServerProcess server;
  {
    int fds[2];
    if (::pipe(fds) != 0) throw std::runtime_error("pipe failed");
    std::fflush(nullptr);
    server.pid = ::fork();
    if (server.pid < 0) throw std::runtime_error("fork failed");
    if (server.pid == 0) {
      ::close(fds[0]);
      serve(fds[1], delay_ms);
    }
    ::close(fds[1]);
    if (::read(fds[0], &server.port, sizeof server.port) !=
            static_cast<ssize_t>(sizeof server.port) ||
        server.port <= 0) {
      std::fprintf(stderr, "error: the loopback server did not start\n");
      return 1;
    }
    ::close(fds[0]);
  }
  g_server_pid = server.pid;
  const std::string immediate = "http://127.0.0.1:" + std::to_string(server.port);
  const std::string delayed = immediate + "/delayed";

  char tmpl[] = "/tmp/covlm-bench-vlm-XXXXXX";
  if (::mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
  const fs::path dir = tmpl;
  struct RemoveDir {
    fs::path p;
    ~RemoveDir() { fs::remove_all(p); }
  } remove_dir{dir};
  const auto frames = write_frames(dir, 4);

  vlm::ImageCache cache;
  const auto ego = cache.get_file(frames[0], pixel_budget);
  const auto road = cache.get_file(frames[1], pixel_budget);
  const std::string body =
      vlm::build_chat_body({kModel, 0.0, 0, 1024, ""}, draft_request(0, ego, road));
  std::printf(
      "vlm  request  body_bytes=%zu  pixel_budget=%jd  images=2x%dx%d  jpeg_bytes=%zu+%zu  "
      "text_bytes=%zu\n",
      body.size(), static_cast<intmax_t>(pixel_budget), ego->width, ego->height, ego->jpeg_size,
      road->jpeg_size, draft_prompt(0).size());

  // Connections, server threads and page faults warmed before anything is measured.
  run_batch(immediate, 32, 200, ego, road);

  int immediate_failed = 0;
  for (int in_flight : {1, 8, 32}) {
    RunStats s = run_batch(immediate, in_flight, requests, ego, road);
    print_run("immediate", in_flight, s);
    immediate_failed += s.failed;
  }

  RunStats slow = run_batch(delayed, 32, delayed_requests, ego, road);
  print_run("delayed", 32, slow);
  const double ideal = 32 * 1000.0 / delay_ms, ratio = slow.rps() / ideal;
  std::printf("vlm  delayed  delay_ms=%d  ideal_rps=%.1f  ratio=%.1f%%  target=90%%  %s\n",
              delay_ms, ideal, 100 * ratio, ratio >= 0.9 && slow.failed == 0 ? "PASS" : "FAIL");
  std::fflush(stdout);

  // Images: requests built on several threads at once, each asking the cache for its two
  // frames, as the drafting stage does; only the first ask of each (content, budget) encodes.
  vlm::ImageCache images;
  const std::vector<int64_t> budgets = {kBudgetSmall, kBudgetLarge};
  std::set<std::pair<std::string, int64_t>> unique;
  for (int i = 0; i < image_requests; ++i) {
    const int64_t b = budgets[static_cast<size_t>(i / 4) % budgets.size()];
    unique.insert({frames[static_cast<size_t>(i % 4)].string(), b});
    unique.insert({frames[static_cast<size_t>((i + 1) % 4)].string(), b});
  }
  RunStats s;
  s.requests = image_requests;
  {
    vlm::VlmClient client(config_for(immediate, 8));
    const auto t0 = Clock::now();
    constexpr int kBuilders = 4;
    std::vector<std::thread> builders;
    for (int t = 0; t < kBuilders; ++t)
      builders.emplace_back([&, t] {
        for (int i = t; i < image_requests; i += kBuilders) {
          const int64_t b = budgets[static_cast<size_t>(i / 4) % budgets.size()];
          const auto e = images.get_file(frames[static_cast<size_t>(i % 4)], b);
          const auto r = images.get_file(frames[static_cast<size_t>((i + 1) % 4)], b);
          client.submit(draft_request(i, e, r));
        }
      });
    // pending() may touch zero while builders are still submitting: count deliveries instead.
    int delivered = 0;
    while (delivered < image_requests)
      for (const vlm::Result& r : client.poll(50)) {
        tally(s, r);
        ++delivered;
      }
    for (auto& b : builders) b.join();
    s.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  }
  // A hit still reads and hashes the whole source file (never served stale): what it costs.
  constexpr int kHits = 200;
  const auto h0 = Clock::now();
  for (int i = 0; i < kHits; ++i) images.get_file(frames[0], kBudgetLarge);
  const double hit_us = 1e6 * std::chrono::duration<double>(Clock::now() - h0).count() / kHits;
  const bool equal = images.encode_count() == unique.size();
  std::printf(
      "vlm  images  requests=%d  frames=%zu  source_bytes=%ju  budgets=%zu  get_file_calls=%d  "
      "rps=%.1f  get_file_hit_us=%.0f  failed=%d\n",
      image_requests, frames.size(), static_cast<uintmax_t>(fs::file_size(frames[0])),
      budgets.size(), 2 * image_requests, s.rps(), hit_us, s.failed);
  std::printf("vlm  images  encodings=%zu  unique_pairs=%zu  %s\n", images.encode_count(),
              unique.size(), equal ? "PASS" : "FAIL");
  return ratio >= 0.9 && slow.failed == 0 && equal && s.failed == 0 && immediate_failed == 0 ? 0
                                                                                             : 1;
}
