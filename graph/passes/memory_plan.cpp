#include "graph/passes/memory_plan.h"

#include <algorithm>
#include <map>
#include <numeric>

namespace dvr {

namespace {

uint64_t align_up(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }

bool overlap_in_time(const BufferRequest& a, const BufferRequest& b) {
  return a.first_step <= b.last_step && b.first_step <= a.last_step;
}

enum class Fit { best, first };

MemoryPlan place_in_order(const std::vector<BufferRequest>& req, const std::vector<size_t>& order,
                          uint64_t alignment, Fit fit) {
  MemoryPlan plan;
  plan.offsets.assign(req.size(), 0);
  std::vector<size_t> placed;
  placed.reserve(req.size());
  std::vector<std::pair<uint64_t, uint64_t>> busy;  // (offset, end) of time-overlapping buffers
  for (size_t idx : order) {
    const uint64_t size = align_up(req[idx].bytes, alignment);
    busy.clear();
    for (size_t p : placed) {
      if (overlap_in_time(req[idx], req[p]))
        busy.emplace_back(plan.offsets[p], plan.offsets[p] + align_up(req[p].bytes, alignment));
    }
    std::sort(busy.begin(), busy.end());
    uint64_t best = UINT64_MAX, best_gap = UINT64_MAX, prev_end = 0;
    for (const auto& b : busy) {
      if (b.first > prev_end) {
        const uint64_t gap = b.first - prev_end;
        if (gap >= size && gap < best_gap && (fit == Fit::best || best == UINT64_MAX)) {
          best = prev_end;
          best_gap = gap;
        }
      }
      prev_end = std::max(prev_end, b.second);
    }
    if (best == UINT64_MAX) best = prev_end;
    plan.offsets[idx] = best;
    plan.arena_bytes = std::max(plan.arena_bytes, best + size);
    placed.push_back(idx);
  }
  return plan;
}

}  // namespace

uint64_t memory_lower_bound(const std::vector<BufferRequest>& req, uint64_t alignment) {
  std::map<int, int64_t> delta;  // step -> change in live bytes
  for (const BufferRequest& r : req) {
    const int64_t s = static_cast<int64_t>(align_up(r.bytes, alignment));
    delta[r.first_step] += s;
    delta[r.last_step + 1] -= s;
  }
  int64_t live = 0, peak = 0;
  for (const auto& d : delta) {
    live += d.second;
    peak = std::max(peak, live);
  }
  return static_cast<uint64_t>(peak);
}

MemoryPlan plan_memory(const std::vector<BufferRequest>& req, uint64_t alignment) {
  std::vector<size_t> base(req.size());
  std::iota(base.begin(), base.end(), 0);
  auto size_of = [&](size_t i) { return align_up(req[i].bytes, alignment); };
  auto span_of = [&](size_t i) { return req[i].last_step - req[i].first_step; };

  struct Strategy {
    const char* name;
    std::vector<size_t> order;
  };
  std::vector<Strategy> strategies;
  {
    std::vector<size_t> o = base;  // largest first; ties: longer lifetime, then earlier start
    std::stable_sort(o.begin(), o.end(), [&](size_t a, size_t b) {
      if (size_of(a) != size_of(b)) return size_of(a) > size_of(b);
      if (span_of(a) != span_of(b)) return span_of(a) > span_of(b);
      return req[a].first_step < req[b].first_step;
    });
    strategies.push_back({"greedy-by-size", o});
  }
  {
    std::vector<size_t> o = base;  // largest size x lifetime first
    std::stable_sort(o.begin(), o.end(), [&](size_t a, size_t b) {
      const double ka = static_cast<double>(size_of(a)) * (span_of(a) + 1);
      const double kb = static_cast<double>(size_of(b)) * (span_of(b) + 1);
      if (ka != kb) return ka > kb;
      return size_of(a) > size_of(b);
    });
    strategies.push_back({"greedy-by-area", o});
  }
  {
    std::vector<size_t> o = base;  // longest-lived first, then size
    std::stable_sort(o.begin(), o.end(), [&](size_t a, size_t b) {
      if (span_of(a) != span_of(b)) return span_of(a) > span_of(b);
      return size_of(a) > size_of(b);
    });
    strategies.push_back({"greedy-by-lifetime", o});
  }
  {
    std::vector<size_t> o = base;  // execution order, as an allocator would see the buffers
    std::stable_sort(o.begin(), o.end(), [&](size_t a, size_t b) {
      if (req[a].first_step != req[b].first_step) return req[a].first_step < req[b].first_step;
      return size_of(a) > size_of(b);
    });
    strategies.push_back({"execution-order", o});
  }

  MemoryPlan best;
  bool have = false;
  auto consider = [&](const std::vector<size_t>& order, Fit fit, const std::string& name) {
    MemoryPlan p = place_in_order(req, order, alignment, fit);
    if (!have || p.arena_bytes < best.arena_bytes) {
      best = std::move(p);
      best.strategy = name;
      have = true;
    }
  };
  for (const Strategy& s : strategies) {
    consider(s.order, Fit::best, std::string(s.name) + "/best-fit");
    consider(s.order, Fit::first, std::string(s.name) + "/first-fit");
  }
  // Squeaky-wheel refinement: buffers that ended up above the lower bound get a higher priority
  // and the placement is redone, a bounded number of times, from two starting priorities
  // (deterministic; stops as soon as the lower bound is reached).
  const uint64_t lower = memory_lower_bound(req, alignment);
  const int rounds = req.size() > 4000 ? 6 : req.size() > 1000 ? 16 : 64;
  for (int pass = 0; pass < 2 && best.arena_bytes > lower; ++pass) {
    std::vector<double> priority(req.size());
    for (size_t i = 0; i < req.size(); ++i)
      priority[i] = static_cast<double>(size_of(i)) * (pass == 0 ? 1.0 : span_of(i) + 1.0);
    const double bump = pass == 0 ? 1.3 : 1.6;
    MemoryPlan current = place_in_order(req, strategies[static_cast<size_t>(pass)].order, alignment, Fit::best);
    for (int r = 0; r < rounds && best.arena_bytes > lower; ++r) {
      for (size_t i = 0; i < req.size(); ++i) {
        if (current.offsets[i] + size_of(i) > lower) priority[i] *= bump;
      }
      std::vector<size_t> o = base;
      std::stable_sort(o.begin(), o.end(), [&](size_t a, size_t b) { return priority[a] > priority[b]; });
      current = place_in_order(req, o, alignment, r % 2 ? Fit::first : Fit::best);
      if (current.arena_bytes < best.arena_bytes) {
        best = current;
        best.strategy = "squeaky-wheel-" + std::to_string(pass) + "." + std::to_string(r + 1);
      }
    }
  }
  best.lower_bound = memory_lower_bound(req, alignment);
  return best;
}

bool memory_plan_is_valid(const std::vector<BufferRequest>& req, const MemoryPlan& plan) {
  if (plan.offsets.size() != req.size()) return false;
  for (size_t i = 0; i < req.size(); ++i) {
    if (plan.offsets[i] % kArenaAlignment != 0) return false;
    if (plan.offsets[i] + req[i].bytes > plan.arena_bytes) return false;
    for (size_t j = i + 1; j < req.size(); ++j) {
      if (!overlap_in_time(req[i], req[j]) || req[i].bytes == 0 || req[j].bytes == 0) continue;
      const uint64_t a0 = plan.offsets[i], a1 = a0 + req[i].bytes;
      const uint64_t b0 = plan.offsets[j], b1 = b0 + req[j].bytes;
      if (a0 < b1 && b0 < a1) return false;
    }
  }
  return true;
}

}  // namespace dvr
