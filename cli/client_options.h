// The VLM client's command-line options, one table for every command that shapes or sends
// requests (covlm build --drafter http, covlm drafts export-batch, covlm eval run). Each row
// holds the option's name, its help, the range its validator accepts and what 0 means where 0
// is special, so the help text and the check are made from the same numbers and the default a
// help shows is always one the check accepts (tests/cli_options_test.cpp holds every command's
// help to that).
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "builder/vlm/client.h"
#include "cli/options.h"

namespace covlm::cli {

// Which groups of client options a command takes.
enum ClientOptionGroup : unsigned {
  kServerOptions = 1,    // --vlm-url, --api-key-env, --skip-preflight is the command's
  kTransportOptions = 2, // in-flight caps, timeouts, the stall watchdog, retries, give-up bound
  kSamplingOptions = 4,  // --max-tokens, --seed, --temperature
  kSeedOption = 8,       // --seed alone (eval run: the release's decoding sets the rest)
  kExtraBodyOption = 16, // --extra-body
};

struct NumberRow {
  const char* name;
  std::variant<int vlm::ClientConfig::*, double vlm::ClientConfig::*> field;
  const char* help;
  double lo, hi;
  ClientOptionGroup group;
};

// The numeric options. A row whose range includes 0 as a special value says so in its help.
inline const std::vector<NumberRow>& client_number_rows() {
  using C = vlm::ClientConfig;
  static const std::vector<NumberRow> rows = {
      {"--max-in-flight", &C::max_in_flight, "requests in flight over all servers", 1, 4096, kTransportOptions},
      {"--max-in-flight-per-server", &C::max_in_flight_per_endpoint,
       "requests in flight per server (0: only the --max-in-flight cap)", 0, 4096, kTransportOptions},
      {"--connect-timeout", &C::connect_timeout_s, "seconds to connect", 0.001, 86400, kTransportOptions},
      {"--timeout", &C::total_timeout_s, "seconds per attempt, connect to last byte", 0.001, 86400, kTransportOptions},
      {"--stall-after", &C::stall_after_s,
       "seconds an attempt may send and receive nothing before it counts as a failure of its server (a reply is "
       "not streamed: longer than the model takes to write one answer; 0: no watchdog)",
       0, 86400, kTransportOptions},
      {"--retries", &C::max_retries, "retries for 429, 5xx, stalls and dropped connections", 0, 1000, kTransportOptions},
      {"--give-up-after", &C::give_up_after_s,
       "seconds: when every server has failed this long, stop, keep what arrived and exit 3 (0: never)", 0, 1e7,
       kTransportOptions},
      {"--max-tokens", &C::max_tokens, "max_tokens per request", 1, 1e6, kSamplingOptions},
      {"--temperature", &C::temperature, "sampling temperature", 0, 10, kSamplingOptions},
  };
  return rows;
}

// --extra-body's check: the client's own (builder/vlm/client.h), as a usage error.
inline CLI::Validator ExtraBody() {
  return CLI::Validator([](std::string& text) { return vlm::extra_body_problem(text); }, "JSON");
}

// Adds the groups' options to `app` (a CLI::App or an option group), bound to `c`; the defaults
// shown are c's values now.
inline void add_client_options(CLI::App& app, vlm::ClientConfig& c, unsigned groups) {
  if (groups & kServerOptions) {
    app.add_option("--vlm-url", c.base_urls,
                   "server base URL, repeatable (requests go to the least busy); default http://127.0.0.1:8000");
    app.add_option("--api-key-env", c.api_key_env,
                   "NAME of the environment variable holding the API key (the key itself is never logged or stored)");
  }
  for (const NumberRow& r : client_number_rows()) {
    if (!(groups & r.group)) continue;
    std::visit([&](auto field) { app.add_option(r.name, c.*field, r.help)->capture_default_str()->check(Finite(r.lo, r.hi)); },
               r.field);
  }
  if (groups & (kSamplingOptions | kSeedOption))
    app.add_option("--seed", c.seed, "sampling seed")->capture_default_str();
  if (groups & kExtraBodyOption)
    app.add_option("--extra-body", c.extra_body,
                   "JSON object merged into every request body, e.g. '{\"repetition_penalty\": 1.05}' or vLLM's "
                   "chat_template_kwargs (not model or messages; no stream, n, or tools: covlm reads one JSON reply)")
        ->check(ExtraBody());
}

}  // namespace covlm::cli
