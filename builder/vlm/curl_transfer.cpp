#include "builder/vlm/curl_transfer.h"

#include <stdexcept>

namespace covlm::vlm {
namespace {
size_t append_to_string(char* data, size_t size, size_t count, void* target) {
  static_cast<std::string*>(target)->append(data, size * count);
  return size * count;
}

// Called by libcurl during the transfer: a change in either count is a byte on the wire.
int note_progress(void* target, curl_off_t, curl_off_t down, curl_off_t, curl_off_t up) {
  auto* t = static_cast<Transfer*>(target);
  if (down != t->bytes_down || up != t->bytes_up) {
    t->bytes_down = down;
    t->bytes_up = up;
    t->last_byte = Clock::now();
  }
  return 0;
}

size_t note_header(char*, size_t size, size_t count, void* target) {
  auto* t = static_cast<Transfer*>(target);
  t->last_byte = Clock::now();
  t->got_headers = true;
  return size * count;
}

void check(CURLcode code, const char* what) {
  if (code != CURLE_OK)
    throw std::runtime_error(std::string("vlm client: curl_easy_setopt(") + what +
                             "): " + curl_easy_strerror(code));
}
}  // namespace

Transfer::~Transfer() {
  if (easy != nullptr) curl_easy_cleanup(easy);
}

void prepare_transfer(Transfer& t, const std::string& url, const std::string& body,
                      curl_slist* headers, const TransferOptions& options) {
  t.easy = curl_easy_init();
  if (t.easy == nullptr) throw std::runtime_error("vlm client: curl_easy_init failed");
  CURL* h = t.easy;
  check(curl_easy_setopt(h, CURLOPT_URL, url.c_str()), "URL");
  check(curl_easy_setopt(h, CURLOPT_PROTOCOLS_STR, "http,https"), "PROTOCOLS_STR");
  check(curl_easy_setopt(h, CURLOPT_POST, 1L), "POST");
  // POSTFIELDS does not copy: the job keeps its body until its result is delivered.
  check(curl_easy_setopt(h, CURLOPT_POSTFIELDS, body.data()), "POSTFIELDS");
  check(curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(body.size())),
        "POSTFIELDSIZE_LARGE");
  check(curl_easy_setopt(h, CURLOPT_HTTPHEADER, headers), "HTTPHEADER");
  check(curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, &append_to_string), "WRITEFUNCTION");
  check(curl_easy_setopt(h, CURLOPT_WRITEDATA, &t.response), "WRITEDATA");
  check(curl_easy_setopt(h, CURLOPT_ERRORBUFFER, t.error.data()), "ERRORBUFFER");
  check(curl_easy_setopt(h, CURLOPT_PRIVATE, &t), "PRIVATE");
  t.last_byte = t.start;
  check(curl_easy_setopt(h, CURLOPT_XFERINFOFUNCTION, &note_progress), "XFERINFOFUNCTION");
  check(curl_easy_setopt(h, CURLOPT_XFERINFODATA, &t), "XFERINFODATA");
  check(curl_easy_setopt(h, CURLOPT_NOPROGRESS, 0L), "NOPROGRESS");
  check(curl_easy_setopt(h, CURLOPT_HEADERFUNCTION, &note_header), "HEADERFUNCTION");
  check(curl_easy_setopt(h, CURLOPT_HEADERDATA, &t), "HEADERDATA");
  check(curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS, options.connect_timeout_ms),
        "CONNECTTIMEOUT_MS");
  check(curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, options.total_timeout_ms), "TIMEOUT_MS");
  // No signals: the client may live in a multi-threaded program.
  check(curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L), "NOSIGNAL");
  check(curl_easy_setopt(h, CURLOPT_ACCEPT_ENCODING, ""), "ACCEPT_ENCODING");
  // Reuse only connections idle under 4 s: vLLM's uvicorn drops idle ones after 5 s, and a
  // request sent on a connection the server is closing is one libcurl resends on its own.
  check(curl_easy_setopt(h, CURLOPT_MAXAGE_CONN, 4L), "MAXAGE_CONN");
  // An empty proxy string turns off the environment's http_proxy/https_proxy/all_proxy.
  if (!options.use_proxy_from_env) check(curl_easy_setopt(h, CURLOPT_PROXY, ""), "PROXY");
}

bool is_retryable_curl_code(CURLcode code) {
  switch (code) {
    case CURLE_COULDNT_RESOLVE_PROXY:
    case CURLE_COULDNT_RESOLVE_HOST:
    case CURLE_COULDNT_CONNECT:
    case CURLE_WEIRD_SERVER_REPLY:
    case CURLE_HTTP2:
    case CURLE_PARTIAL_FILE:
    case CURLE_OPERATION_TIMEDOUT:
    case CURLE_SSL_CONNECT_ERROR:
    case CURLE_GOT_NOTHING:
    case CURLE_SEND_ERROR:
    case CURLE_RECV_ERROR:
    case CURLE_HTTP2_STREAM:
    case CURLE_AGAIN:
    case CURLE_HTTP3:
    case CURLE_QUIC_CONNECT_ERROR:
      return true;
    default:
      return false;
  }
}

std::string describe_curl_failure(CURLcode code, const char* error_buffer) {
  std::string text = curl_easy_strerror(code);
  if (error_buffer != nullptr && *error_buffer != '\0')
    text += std::string(" (") + error_buffer + ")";
  return text;
}

long http_status_of(CURL* easy) {
  long status = 0;
  if (curl_easy_getinfo(easy, CURLINFO_RESPONSE_CODE, &status) != CURLE_OK) return 0;
  return status;
}

double retry_after_s_of(CURL* easy) {
  curl_off_t seconds = 0;
  if (curl_easy_getinfo(easy, CURLINFO_RETRY_AFTER, &seconds) != CURLE_OK || seconds <= 0)
    return -1;
  return static_cast<double>(seconds);
}

}  // namespace covlm::vlm
