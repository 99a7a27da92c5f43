#include "exports/release_controls.h"

#include <algorithm>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>

namespace covlm::exports {

namespace {

inline constexpr const char* kAlgorithm =
    "covlm-shuffle-v2: per split, splitmix64 seeded with seed ^ fnv1a64(split); the split's donor frames "
    "(sorted by sample id) in Fisher-Yates order; recipient i (sorted by sample id) takes the i-th donor unless it "
    "shares the recipient's sequence; those left without a donor take one along a shortest augmenting path, "
    "scanning donors in the drawn order";

uint64_t fnv1a64(const std::string& s) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : s) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}

void fisher_yates(std::vector<size_t>& v, SplitMix64& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[rng.below(i)]);
}

constexpr size_t kNone = static_cast<size_t>(-1);

// donor_of[i] (an index into the donors) for every recipient; rseq / dseq are dense sequence
// ids. The caller has checked Hall's condition, so every augmenting search succeeds.
std::vector<size_t> draw_assignment(const std::vector<size_t>& rseq, const std::vector<size_t>& dseq, SplitMix64& rng) {
  const size_t r = rseq.size(), m = dseq.size();
  std::vector<size_t> order(m);
  for (size_t k = 0; k < m; ++k) order[k] = k;
  fisher_yates(order, rng);
  std::vector<size_t> donor_of(r, kNone), owner(m, kNone);
  for (size_t i = 0; i < r; ++i)
    if (dseq[order[i]] != rseq[i]) {
      donor_of[i] = order[i];
      owner[order[i]] = i;
    }
  std::vector<size_t> via(m);
  std::vector<char> seen(m);
  for (size_t u = 0; u < r; ++u) {
    if (donor_of[u] != kNone) continue;
    std::fill(seen.begin(), seen.end(), 0);
    std::vector<size_t> queue{u};
    size_t free_donor = kNone;
    for (size_t q = 0; q < queue.size() && free_donor == kNone; ++q) {
      const size_t x = queue[q];
      for (size_t d : order) {
        if (seen[d] || dseq[d] == rseq[x]) continue;
        seen[d] = 1;
        via[d] = x;
        if (owner[d] == kNone) {
          free_donor = d;
          break;
        }
        queue.push_back(owner[d]);
      }
    }
    if (free_donor == kNone) throw std::logic_error("shuffled controls: no augmenting path on a feasible split");
    for (size_t d = free_donor;;) {
      const size_t x = via[d], previous = donor_of[x];
      donor_of[x] = d;
      owner[d] = x;
      if (x == u) break;
      d = previous;
    }
  }
  return donor_of;
}

bool by_sample(const ControlFrame& a, const ControlFrame& b) {
  return a.split != b.split ? a.split < b.split : a.sample_id < b.sample_id;
}

}  // namespace

ShuffledControls assign_shuffled_controls(std::vector<ControlFrame> recipients, std::vector<ControlFrame> donors,
                                          uint64_t seed) {
  ShuffledControls out;
  out.seed = seed;
  std::sort(recipients.begin(), recipients.end(), by_sample);
  std::sort(donors.begin(), donors.end(), by_sample);
  std::map<std::string, std::pair<std::vector<const ControlFrame*>, std::vector<const ControlFrame*>>> by_split;
  for (const auto& f : recipients) by_split[f.split].first.push_back(&f);
  for (const auto& f : donors)
    if (auto it = by_split.find(f.split); it != by_split.end()) it->second.second.push_back(&f);

  for (const auto& [split, members] : by_split) {
    const auto& [rec, don] = members;
    SplitControls sc;
    sc.split = split;
    sc.frames = static_cast<int>(rec.size());
    sc.donors = static_cast<int>(don.size());
    std::map<std::string, size_t> seq_ids;
    std::map<std::string, size_t> r_count, d_count;
    for (const auto* f : rec) ++r_count[f->sequence_id];
    for (const auto* f : don) ++d_count[f->sequence_id];
    for (const auto* v : {&r_count, &d_count})
      for (const auto& [s, c] : *v) seq_ids.emplace(s, seq_ids.size());
    sc.sequences = static_cast<int>(r_count.size());
    // Hall's condition: recipients of one sequence need as many donors outside it (and all
    // recipients together as many donors, implied when they span two sequences).
    for (const auto& [s, n] : r_count) {
      const size_t outside = don.size() - (d_count.count(s) ? d_count.at(s) : 0);
      if (n > outside && sc.reason.empty())
        sc.reason = seq_ids.size() < 2
                        ? "split '" + split + "' has one sequence (" + s +
                              "): a shuffled control needs a donor frame from another sequence"
                        : "sequence " + s + " has " + std::to_string(n) + " evaluated frames of split '" + split +
                              "' but only " + std::to_string(outside) + " donor frames exist in its other sequences";
    }
    if (sc.reason.empty() && rec.size() > don.size())
      sc.reason = "split '" + split + "' has more evaluated frames than donor frames";
    if (sc.reason.empty()) {
      std::vector<size_t> rseq(rec.size()), dseq(don.size());
      for (size_t i = 0; i < rec.size(); ++i) rseq[i] = seq_ids.at(rec[i]->sequence_id);
      for (size_t k = 0; k < don.size(); ++k) dseq[k] = seq_ids.at(don[k]->sequence_id);
      SplitMix64 rng{seed ^ fnv1a64(split)};
      const auto donor_of = draw_assignment(rseq, dseq, rng);
      std::vector<bool> used(don.size(), false);
      for (size_t i = 0; i < rec.size(); ++i) {
        const ControlFrame& r = *rec[i];
        const ControlFrame& d = *don[donor_of[i]];
        if (used[donor_of[i]] || d.sequence_id == r.sequence_id)
          throw std::logic_error("shuffled controls: the assignment for " + r.sample_id + " breaks its invariant");
        used[donor_of[i]] = true;
        out.assignments.push_back({r.sample_id, r.split, r.sequence_id, d.sample_id, d.sequence_id, d.infra_image});
      }
      sc.assigned = true;
    }
    out.splits.push_back(std::move(sc));
  }
  std::sort(out.assignments.begin(), out.assignments.end(),
            [](const ControlAssignment& a, const ControlAssignment& b) { return a.sample_id < b.sample_id; });
  return out;
}

nlohmann::json shuffled_controls_json(const ShuffledControls& c) {
  nlohmann::json j = nlohmann::json::object();
  j["seed"] = c.seed;
  j["algorithm"] = kAlgorithm;
  nlohmann::json a = nlohmann::json::array();
  for (const auto& x : c.assignments)
    a.push_back({{"sample_id", x.sample_id},
                 {"split", x.split},
                 {"sequence_id", x.sequence_id},
                 {"donor_sample_id", x.donor_sample_id},
                 {"donor_sequence_id", x.donor_sequence_id},
                 {"donor_infra_image", x.donor_infra_image}});
  j["assignments"] = std::move(a);
  nlohmann::json s = nlohmann::json::array();
  for (const auto& x : c.splits)
    s.push_back({{"split", x.split},
                 {"frames", x.frames},
                 {"donors", x.donors},
                 {"sequences", x.sequences},
                 {"assigned", x.assigned},
                 {"reason", x.reason.empty() ? nlohmann::json() : nlohmann::json(x.reason)}});
  j["splits"] = std::move(s);
  return j;
}

}  // namespace covlm::exports
