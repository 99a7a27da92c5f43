#include "builder/synth/population.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <numbers>

#include "builder/synth/routes.h"

namespace covlm::synth {
namespace {

using spd::ObjectClass;
using Vec2 = Eigen::Vector2d;
constexpr double kPi = std::numbers::pi;

// ---- overlap bookkeeping -------------------------------------------------------------------

struct Box2 {
  Vec2 c;
  double yaw, hl, hw;  // half length, half width
};

bool overlap(const Box2& a, const Box2& b, double margin) {
  const double ra = std::hypot(a.hl, a.hw), rb = std::hypot(b.hl, b.hw);
  if ((a.c - b.c).norm() > ra + rb + margin) return false;
  // Separating axis test over the four edge normals.
  const std::array<Vec2, 4> axes = {Vec2(std::cos(a.yaw), std::sin(a.yaw)),
                                    Vec2(-std::sin(a.yaw), std::cos(a.yaw)),
                                    Vec2(std::cos(b.yaw), std::sin(b.yaw)),
                                    Vec2(-std::sin(b.yaw), std::cos(b.yaw))};
  const auto extent = [](const Box2& x, const Vec2& axis) {
    const Vec2 u(std::cos(x.yaw), std::sin(x.yaw)), v(-std::sin(x.yaw), std::cos(x.yaw));
    return x.hl * std::abs(u.dot(axis)) + x.hw * std::abs(v.dot(axis));
  };
  for (const Vec2& ax : axes) {
    const double dist = std::abs((b.c - a.c).dot(ax));
    if (dist > extent(a, ax) + extent(b, ax) + margin) return false;
  }
  return true;
}

ObjectClass traffic_vehicle(Rng& rng) {
  const double u = rng.uniform();
  return u < 0.72 ? ObjectClass::Car
         : u < 0.86 ? ObjectClass::Van
         : u < 0.94 ? ObjectClass::Truck
                    : ObjectClass::Bus;
}

constexpr double kEgoClearance = 3.8;

bool is_person(ObjectClass c) {
  return c == ObjectClass::Pedestrian || c == ObjectClass::Barrowlist;
}

// Boxes of every accepted actor at fixed sample times; a candidate fits if it never overlaps.
class Occupancy {
 public:
  Occupancy(double duration) {
    for (double t = -0.5; t <= duration + 0.5; t += 0.2) times_.push_back(t);
  }

  bool fits(const Actor& a) const {
    const auto boxes = sample(a);
    for (size_t i = 0; i < placed_.size(); ++i) {
      const auto& other = placed_[i];
      // People in a group may walk close together; everything else keeps a clear gap.
      const double margin = is_person(a.type) && is_person(other.type) ? 0.05 : 0.25;
      for (size_t k = 0; k < times_.size(); ++k) {
        if (!boxes[k].exists || !other.boxes[k].exists) continue;
        if (overlap(boxes[k].box, other.boxes[k].box, margin)) return false;
        // The roadside labels the ego too; keeping every actor's centre more than the 3 m
        // matching radius (plus motion between the two sides' timestamps) from the ego's means
        // that label can never be matched to a cooperative box.
        if (i == 0 && (boxes[k].box.c - other.boxes[k].box.c).norm() < kEgoClearance) return false;
      }
    }
    return true;
  }

  // The first actor placed is the ego.
  void place(const Actor& a) { placed_.push_back({a.type, sample(a)}); }

 private:
  struct Sample {
    bool exists = false;
    Box2 box{};
  };
  struct Placed {
    ObjectClass type;
    std::vector<Sample> boxes;
  };

  std::vector<Sample> sample(const Actor& a) const {
    std::vector<Sample> out(times_.size());
    for (size_t k = 0; k < times_.size(); ++k) {
      if (!exists_at(a, times_[k])) continue;
      const ActorState st = state_at(a, times_[k]);
      out[k] = {true, {st.p, st.yaw, a.l / 2, a.w / 2}};
    }
    return out;
  }

  std::vector<double> times_;
  std::vector<Placed> placed_;
};

// ---- speed profiles ------------------------------------------------------------------------

// Moves at `v` from path distance s0 and brakes at `decel` to stop exactly at `s_stop`.
SpeedProfile cruise_then_stop(double s0, double v, double s_stop, double decel) {
  SpeedProfile sp;
  sp.s0 = s0;
  sp.v0 = v;
  const double brake_dist = v * v / (2 * decel);
  const double cruise = std::max(0.0, (s_stop - s0 - brake_dist) / v);
  sp.phases = {{cruise, 0.0}, {v / decel + 1.0, -decel}};
  return sp;
}

// Waits at s0 until t_start, walks the path at `v` (1 m/s^2 either way) and stops at its end.
SpeedProfile wait_walk_stop(double t_start, double v, double length) {
  SpeedProfile sp;
  constexpr double a = 1.0;
  if (t_start >= 0) {
    sp.v0 = 0;
    sp.v_max = v;
    const double cruise = std::max(0.0, (length - v * v / a) / v);
    sp.phases = {{t_start, 0.0}, {v / a, a}, {cruise, 0.0}, {v / a + 1.0, -a}};
  } else {
    // Already under way at t = 0: started walking at t_start (< 0) at full speed.
    sp.s0 = std::min(length - v * v / (2 * a), v * -t_start);
    sp.v0 = v;
    sp.v_max = v;
    const double cruise = std::max(0.0, (length - sp.s0 - v * v / (2 * a)) / v);
    sp.phases = {{cruise, 0.0}, {v / a + 1.0, -a}};
  }
  return sp;
}

// ---- the scene -----------------------------------------------------------------------------

class Scene {
 public:
  Scene(const RoadLayout& L, const Actor& ego, const EgoArms& arms, const SignalPlan& sig,
        double duration, Rng& rng)
      : L_(L), arms_(arms), sig_(sig), T_(duration), rng_(rng), occ_(duration) {
    occ_.place(ego);
    hw_ = road_half_width(L);
  }

  std::vector<Actor>& actors() { return actors_; }
  bool has(ObjectClass c) const {
    return std::any_of(actors_.begin(), actors_.end(), [&](const Actor& a) { return a.type == c; });
  }

  // Each spawner tries to add one actor (or a small group) of the given class; returns how many
  // it added.
  int parked_row(ObjectClass first) {
    const int arm = pick_arm();
    const double side = rng_.sign();
    const double d = side * (hw_ + 1.15);
    double s = rng_.uniform(hw_ + 5.0, far_end(arm, 60.0));
    const int n = rng_.uniform_int(2, 5);
    int added = 0;
    for (int i = 0; i < n; ++i) {
      const ObjectClass c = i == 0 ? first : pick_vehicle_for_parking();
      Actor a = base(c, "parked");
      s += a.l / 2;
      const double yaw = arm_yaw(L_, arm) + (side > 0 ? kPi : 0.0) + rng_.normal(0, 0.03);
      a.path = straight_path(arm_point(L_, arm, s, d),
                             arm_point(L_, arm, s, d) + 0.1 * Vec2(std::cos(yaw), std::sin(yaw)));
      a.parked = true;
      s += a.l / 2 + (rng_.chance(0.6) ? rng_.uniform(0.7, 1.4) : rng_.uniform(3.0, 9.0));
      added += try_add(std::move(a));
    }
    return added;
  }

  int cones() {
    const int arm = pick_arm();
    const double side = rng_.sign();
    const double d = side * (hw_ - 0.35);
    double s = rng_.uniform(hw_ + 8.0, far_end(arm, 55.0));
    const int n = rng_.uniform_int(3, 6);
    int added = 0;
    for (int i = 0; i < n; ++i) {
      Actor a = base(ObjectClass::TrafficCone, "parked");
      const Vec2 p = arm_point(L_, arm, s, d);
      a.path = straight_path(p, p + 0.1 * arm_direction(L_, arm));
      a.parked = true;
      s += rng_.uniform(2.0, 3.0);
      added += try_add(std::move(a));
    }
    return added;
  }

  // A queue at the stop line of an arm that is red at the start and turns green in time.
  int queue(ObjectClass first) {
    std::vector<int> arms;
    for (int arm = 0; arm < 4; ++arm)
      if (!sig_.green(arm, 0) && sig_.switch_time < T_ - 2.0) arms.push_back(arm);
    if (arms.empty()) return 0;
    int arm = arms[static_cast<size_t>(rng_.uniform_int(0, static_cast<int>(arms.size()) - 1))];
    // Queues beside the ego, where both cameras see them, are the common case.
    if (std::find(arms.begin(), arms.end(), arms_.entry) != arms.end() && rng_.chance(0.5)) arm = arms_.entry;
    const int lane = rng_.uniform_int(0, L_.lanes_per_direction - 1);
    const int n = rng_.uniform_int(1, 4);
    double s_back = L_.stop_line_offset + 1.0;  // front of the next vehicle in the queue
    int added = 0;
    for (int rank = 0; rank < n; ++rank) {
      const ObjectClass c = rank == 0 ? first : pick_vehicle_for_traffic();
      Actor a = base(c, "queue");
      RouteSpec r = lane_route(arm, lane);
      const double s_centre = s_back + a.l / 2;
      s_back += a.l + rng_.uniform(1.8, 3.0);
      a.path = route_path(L_, r);
      const bool heavy = c == ObjectClass::Bus || c == ObjectClass::Truck;
      a.speed.s0 = r.start_s - s_centre;
      a.speed.v0 = 0;
      a.speed.v_max = heavy ? rng_.uniform(8.0, 9.5) : rng_.uniform(9.5, 12.0);
      const double t_go = sig_.switch_time + rng_.uniform(0.8, 1.3) + 1.4 * rank;
      a.speed.phases = {{t_go, 0.0}, {60.0, heavy ? 1.3 : 2.0}};
      if (r.turn != Turn::Straight) a.speed.v_max = rng_.uniform(6.0, 7.5);
      added += try_add(std::move(a));
    }
    return added;
  }

  // A vehicle that crosses the stop line at constant speed while its light is green.
  int through(ObjectClass c) {
    const int arm = pick_arm();
    const int lane = rng_.uniform_int(0, L_.lanes_per_direction - 1);
    RouteSpec r = lane_route(arm, lane);
    const bool turning = r.turn != Turn::Straight;
    const bool heavy = c == ObjectClass::Bus || c == ObjectClass::Truck;
    const double v = turning ? rng_.uniform(5.5, 7.5)
                             : (heavy ? rng_.uniform(7.5, 9.5) : rng_.uniform(8.5, 13.0));
    const double clear = (2.0 * L_.stop_line_offset + 10.0) / v;  // time to clear the junction
    double lo, hi;
    if (sig_.green(arm, 0)) {
      lo = -8.0;
      hi = std::min(sig_.switch_time, 1e6) - clear;
    } else {
      lo = sig_.switch_time + 6.0;  // behind the queue that moves off first
      hi = T_ + 4.0;
    }
    hi = std::min(hi, T_ + 4.0);
    if (hi <= lo) return 0;
    const double t_cross = rng_.uniform(lo, hi);
    Actor a = base(c, turning ? "turning" : "through");
    r.start_s = L_.stop_line_offset + std::max(0.0, v * t_cross) + 40.0;
    a.path = route_path(L_, r);
    a.speed.s0 = (r.start_s - L_.stop_line_offset) - v * t_cross;
    a.speed.v0 = v;
    return try_add(std::move(a));
  }

  // A vehicle driving ahead of the ego on its entry arm, in the same direction and at about its
  // speed, through the junction on green: it stays in the ego's view for most of the sequence.
  int lead(ObjectClass c) {
    if (!sig_.green(arms_.entry, 0)) return 0;
    const int lane = rng_.uniform_int(0, L_.lanes_per_direction - 1);
    RouteSpec r = lane_route(arms_.entry, lane);
    const bool turning = r.turn != Turn::Straight;
    const double v = turning ? rng_.uniform(5.5, 7.0) : std::max(6.0, arms_.v0 + rng_.uniform(-0.5, 1.5));
    const double ahead = rng_.uniform(12.0, 70.0);
    const double s_now = arms_.start_s - ahead;  // distance from the centre at t = 0
    const double clear = (s_now + L_.stop_line_offset + 10.0) / v;
    if (s_now > L_.stop_line_offset && clear > sig_.switch_time) return 0;  // would meet the red
    Actor a = base(c, "lead");
    r.start_s = std::max(arms_.start_s + 20.0, 200.0);
    a.path = route_path(L_, r);
    a.speed.s0 = r.start_s - s_now;
    a.speed.v0 = v;
    return try_add(std::move(a));
  }

  // A vehicle that reaches its stop line after its light turned red, and stops in the queue.
  int late_stop(ObjectClass c) {
    if (sig_.switch_time > T_ - 3.0 || sig_.switch_time < 1.0) return 0;
    std::vector<int> arms;
    for (int arm = 0; arm < 4; ++arm)
      if (sig_.green(arm, 0)) arms.push_back(arm);
    const int arm = arms[static_cast<size_t>(rng_.uniform_int(0, static_cast<int>(arms.size()) - 1))];
    const int lane = rng_.uniform_int(0, L_.lanes_per_direction - 1);
    Actor a = base(c, "late_stop");
    RouteSpec r;
    r.arm = arm;
    r.lane = lane;
    r.start_s = 200.0;
    r.end_s = 200.0;
    a.path = route_path(L_, r);
    const int rank = late_rank_[static_cast<size_t>(arm * 4 + lane)]++;
    const double s_stop_centre = L_.stop_line_offset + 1.0 + a.l / 2 + rank * 7.0;
    const double v = rng_.uniform(8.0, 11.0);
    const double decel = rng_.uniform(1.8, 2.6);
    const double t_arrive = rng_.uniform(sig_.switch_time + 1.0, std::max(sig_.switch_time + 1.5, T_ - 1.0));
    const double brake_time = v / decel;
    const double brake_dist = v * v / (2 * decel);
    const double s_path_stop = r.start_s - s_stop_centre;
    // At t = 0 the vehicle is cruising; it brakes over the last brake_time before t_arrive.
    const double t_brake = t_arrive - brake_time;
    if (t_brake < 0) return 0;
    a.speed = cruise_then_stop(s_path_stop - brake_dist - v * t_brake, v, s_path_stop, decel);
    if (a.speed.s0 < 0) return 0;
    return try_add(std::move(a));
  }

  // Cyclists, tricyclists and motorcyclists riding straight along the road edge on green.
  int rider(ObjectClass c) {
    const int arm = pick_arm();
    const double v = c == ObjectClass::Motorcyclist ? rng_.uniform(6.0, 9.0)
                     : c == ObjectClass::Tricyclist ? rng_.uniform(3.0, 4.5)
                                                    : rng_.uniform(3.2, 5.5);
    const double clear = (2.0 * L_.stop_line_offset + 6.0) / v;
    double lo, hi;
    if (sig_.green(arm, 0)) {
      lo = -20.0;
      hi = std::min(sig_.switch_time, 1e6) - clear;
    } else {
      lo = sig_.switch_time + 2.0;
      hi = T_ + 6.0;
    }
    hi = std::min(hi, T_ + 6.0);
    if (hi <= lo) return 0;
    const double t_cross = rng_.uniform(lo, hi);
    Actor a = base(c, "rider");
    RouteSpec r;
    r.arm = arm;
    r.lateral = hw_ - 0.45;
    r.start_s = L_.stop_line_offset + std::max(0.0, v * t_cross) + 30.0;
    r.end_s = 200.0;
    a.path = route_path(L_, r);
    a.speed.s0 = (r.start_s - L_.stop_line_offset) - v * t_cross;
    a.speed.v0 = v;
    return try_add(std::move(a));
  }

  // Slow cyclists and people walking or pushing barrows along a sidewalk, alone or in a group.
  int sidewalk(ObjectClass c) {
    const int arm = pick_arm();
    const double side = rng_.sign();
    const bool riding = c == ObjectClass::Cyclist;
    const double d0 = side * (riding ? hw_ + 0.6 : hw_ + rng_.uniform(2.4, 3.3));
    const bool outward = rng_.chance(0.5);
    const double v = riding ? rng_.uniform(1.5, 2.2)
                     : c == ObjectClass::Barrowlist ? rng_.uniform(0.6, 1.1)
                                                    : rng_.uniform(0.9, 1.5);
    const double s_lo = hw_ + 1.0, s_hi = 110.0;
    const double s_start = rng_.uniform(s_lo + 3.0, far_end(arm, 65.0));
    const int n = riding ? 1 : (rng_.chance(0.5) ? rng_.uniform_int(2, 4) : 1);
    int added = 0;
    for (int i = 0; i < n; ++i) {
      const ObjectClass ci = i == 0 ? c : ObjectClass::Pedestrian;
      Actor a = base(ci, riding ? "slow_rider" : "walker");
      const double d = d0 - side * 0.85 * i;  // side by side, towards the road
      const double s_end = outward ? s_hi : s_lo;
      a.path = straight_path(arm_point(L_, arm, s_start, d), arm_point(L_, arm, s_end, d));
      a.speed = cruise_then_stop(0.0, v, a.path.length(), 0.8);
      added += try_add(std::move(a));
    }
    return added;
  }

  // A group of one to four people on a crosswalk, crossing while the arm's traffic has red.
  int crossing(ObjectClass first) {
    const int arm = pick_arm();
    const double half = hw_ + 1.5;
    const double dir = rng_.sign();
    const double s_mid = L_.crosswalk_offset + rng_.uniform(-1.2, 1.2);
    const double v = rng_.uniform(1.1, 1.6);
    const double length = 2 * half;
    double t_start;
    if (!sig_.green(arm, 0)) {
      // Red from the start: on the way already, or setting off before the light changes.
      const double latest = std::min(sig_.switch_time, T_ + 5.0) - length / v - 1.0;
      t_start = rng_.uniform(-length / v + 2.0, std::max(-length / v + 2.5, latest));
    } else {
      if (sig_.switch_time > T_ - 1.0) return 0;
      t_start = sig_.switch_time + rng_.uniform(0.5, 2.5);  // waiting at the curb until then
    }
    const int n = rng_.chance(0.6) ? rng_.uniform_int(2, 4) : 1;
    int added = 0;
    for (int i = 0; i < n; ++i) {
      const ObjectClass c = i == 0 ? first : (rng_.chance(0.9) ? ObjectClass::Pedestrian : ObjectClass::Barrowlist);
      Actor a = base(c, "crossing");
      const double ds = (i % 2 == 0 ? 1.0 : -1.0) * 0.45 * ((i + 1) / 2) * 2.0;
      const double back = (i / 2) * 0.9;  // the second row walks a little behind
      const Vec2 from = arm_point(L_, arm, s_mid + ds, -dir * (half + back));
      const Vec2 to = arm_point(L_, arm, s_mid + ds, dir * half);
      a.path = straight_path(from, to);
      a.speed = wait_walk_stop(t_start + rng_.uniform(0.0, 0.4) + back / v, v, a.path.length());
      added += try_add(std::move(a));
    }
    return added;
  }

  // A bus waiting at a stop on an outbound lane, pulling away during the sequence.
  int bus_stop() {
    if (T_ < 6.0) return 0;
    const int arm = rng_.uniform_int(0, 3);
    Actor a = base(ObjectClass::Bus, "bus_stop");
    RouteSpec r;
    r.arm = (arm + 2) % 4;  // enters on the opposite arm, so it leaves along `arm`
    r.lane = L_.lanes_per_direction - 1;
    r.start_s = 30.0;
    r.end_s = 220.0;
    a.path = route_path(L_, r);
    const double s_stop = rng_.uniform(35.0, 60.0);
    a.speed.s0 = r.start_s + s_stop;
    a.speed.v0 = 0;
    a.speed.v_max = rng_.uniform(8.0, 9.5);
    a.speed.phases = {{rng_.uniform(2.0, T_ - 3.0), 0.0}, {60.0, 1.0}};
    return try_add(std::move(a));
  }

 private:
  Actor base(ObjectClass c, const char* role) {
    Actor a;
    a.type = c;
    random_size(c, rng_, a.l, a.w, a.h);
    a.colour_seed = rng_.uniform_int(0, 1 << 30);
    a.role = role;
    return a;
  }

  // A lane's route: straight, or left from the innermost lane, right from the outermost.
  RouteSpec lane_route(int arm, int lane) {
    RouteSpec r;
    r.arm = arm;
    r.lane = lane;
    r.start_s = 200.0;
    r.end_s = 220.0;
    const double u = rng_.uniform();
    if (lane == 0 && u < 0.3) r.turn = Turn::Left;
    else if (lane == L_.lanes_per_direction - 1 && u < 0.3) r.turn = Turn::Right;
    return r;
  }

  ObjectClass pick_vehicle_for_parking() {
    const double u = rng_.uniform();
    return u < 0.7 ? ObjectClass::Car : (u < 0.9 ? ObjectClass::Van : ObjectClass::Truck);
  }
  ObjectClass pick_vehicle_for_traffic() { return traffic_vehicle(rng_); }

  int try_add(Actor a) {
    if (!occ_.fits(a)) return 0;
    occ_.place(a);
    actors_.push_back(std::move(a));
    return 1;
  }

  // Street furniture and traffic cluster where a camera looks: along the arms the ego drives in
  // on and out along (its forward camera) and the two arms the roadside camera looks along; the
  // rest spreads thinly over all four arms.
  int pick_arm() {
    std::array<double, 4> w{0.0125, 0.0125, 0.0125, 0.0125};
    w[static_cast<size_t>(arms_.exit)] += 0.62;
    w[static_cast<size_t>(arms_.entry)] += 0.10;
    for (int a : arms_.roadside) w[static_cast<size_t>(a)] += 0.10;
    double total = 0;
    for (double x : w) total += x;
    double u = rng_.uniform(0.0, total);
    for (int a = 0; a < 4; ++a) {
      if (u < w[static_cast<size_t>(a)]) return a;
      u -= w[static_cast<size_t>(a)];
    }
    return 3;
  }

  // How far out things are placed along an arm: the ego drives far out along its exit arm and
  // keeps looking ahead, so that arm is furnished almost to its end.
  // On the exit arm: up to 80 m beyond where the ego ends up; on the entry arm: ahead of the ego.
  double far_end(int arm, double usual) const {
    if (arm == arms_.exit) return std::min(L_.arm_length - 10.0, std::max(usual, arms_.exit_reach + 80.0));
    if (arm == arms_.entry) return std::max(hw_ + 12.0, std::min(usual, arms_.start_s - 5.0));
    return usual;
  }

  const RoadLayout& L_;
  EgoArms arms_;
  const SignalPlan& sig_;
  double T_;
  Rng& rng_;
  Occupancy occ_;
  double hw_ = 7.0;
  std::vector<Actor> actors_;
  std::array<int, 16> late_rank_{};
};

}  // namespace

void random_size(ObjectClass c, Rng& rng, double& l, double& w, double& h) {
  switch (c) {
    case ObjectClass::Car: l = rng.uniform(4.2, 4.9); w = rng.uniform(1.75, 1.95); h = rng.uniform(1.4, 1.6); return;
    case ObjectClass::Van: l = rng.uniform(4.8, 5.5); w = rng.uniform(1.9, 2.1); h = rng.uniform(1.9, 2.3); return;
    case ObjectClass::Truck: l = rng.uniform(6.5, 9.5); w = rng.uniform(2.3, 2.6); h = rng.uniform(2.8, 3.5); return;
    case ObjectClass::Bus: l = rng.uniform(10.5, 12.5); w = rng.uniform(2.45, 2.6); h = rng.uniform(3.0, 3.4); return;
    case ObjectClass::Pedestrian: l = rng.uniform(0.4, 0.6); w = rng.uniform(0.45, 0.65); h = rng.uniform(1.55, 1.85); return;
    case ObjectClass::Cyclist: l = rng.uniform(1.6, 1.9); w = rng.uniform(0.55, 0.7); h = rng.uniform(1.6, 1.8); return;
    case ObjectClass::Tricyclist: l = rng.uniform(2.4, 2.9); w = rng.uniform(1.1, 1.3); h = rng.uniform(1.6, 1.9); return;
    case ObjectClass::Motorcyclist: l = rng.uniform(1.9, 2.2); w = rng.uniform(0.7, 0.9); h = rng.uniform(1.5, 1.7); return;
    case ObjectClass::Barrowlist: l = rng.uniform(1.2, 1.6); w = rng.uniform(0.6, 0.9); h = rng.uniform(1.4, 1.7); return;
    case ObjectClass::TrafficCone: l = rng.uniform(0.35, 0.45); w = l; h = rng.uniform(0.6, 0.8); return;
  }
}

std::vector<Actor> make_population(const RoadLayout& layout, const Actor& ego, const EgoArms& arms,
                                   const SignalPlan& signal, const PopulationRequest& req,
                                   Rng& rng) {
  if (req.count <= 0) return {};
  Scene scene(layout, ego, arms, signal, req.duration, rng);
  // One of each class first (several spawners and tries each, since a spot may be taken),
  // then a weighted mix until the target is met or the scene runs out of room.
  using Spawn = std::function<int()>;
  struct ClassSpawners {
    ObjectClass type;
    std::vector<Spawn> spawners;
  };
  const std::array<ClassSpawners, 10> each_class = {{
      {ObjectClass::Car, {[&] { return scene.through(ObjectClass::Car); }, [&] { return scene.parked_row(ObjectClass::Car); }}},
      {ObjectClass::Truck, {[&] { return scene.parked_row(ObjectClass::Truck); }, [&] { return scene.through(ObjectClass::Truck); }}},
      {ObjectClass::Van, {[&] { return scene.parked_row(ObjectClass::Van); }, [&] { return scene.through(ObjectClass::Van); }}},
      {ObjectClass::Bus, {[&] { return scene.bus_stop(); }, [&] { return scene.through(ObjectClass::Bus); },
                          [&] { return scene.queue(ObjectClass::Bus); }}},
      {ObjectClass::Pedestrian, {[&] { return scene.crossing(ObjectClass::Pedestrian); },
                                 [&] { return scene.sidewalk(ObjectClass::Pedestrian); }}},
      {ObjectClass::Cyclist, {[&] { return scene.rider(ObjectClass::Cyclist); }, [&] { return scene.sidewalk(ObjectClass::Cyclist); }}},
      {ObjectClass::Tricyclist, {[&] { return scene.rider(ObjectClass::Tricyclist); }}},
      {ObjectClass::Motorcyclist, {[&] { return scene.rider(ObjectClass::Motorcyclist); }}},
      {ObjectClass::Barrowlist, {[&] { return scene.sidewalk(ObjectClass::Barrowlist); },
                                 [&] { return scene.crossing(ObjectClass::Barrowlist); }}},
      {ObjectClass::TrafficCone, {[&] { return scene.cones(); }}},
  }};
  for (const auto& c : each_class)
    for (int attempt = 0; attempt < 40 && !scene.has(c.type); ++attempt)
      c.spawners[static_cast<size_t>(attempt) % c.spawners.size()]();

  struct Weighted {
    double weight;
    Spawn spawn;
  };
  const std::array<Weighted, 12> mix = {{
      {1.5, [&] { return scene.parked_row(ObjectClass::Car); }},
      {0.5, [&] { return scene.cones(); }},
      {2.5, [&] { return scene.queue(ObjectClass::Car); }},
      {3.0, [&] { return scene.through(traffic_vehicle(rng)); }},
      {4.0, [&] { return scene.lead(traffic_vehicle(rng)); }},
      {1.5, [&] { return scene.late_stop(ObjectClass::Car); }},
      {1.5, [&] { return scene.rider(rng.chance(0.5) ? ObjectClass::Cyclist : ObjectClass::Motorcyclist); }},
      {0.6, [&] { return scene.rider(ObjectClass::Tricyclist); }},
      {0.8, [&] { return scene.sidewalk(ObjectClass::Cyclist); }},
      {2.5, [&] { return scene.crossing(ObjectClass::Pedestrian); }},
      {2.0, [&] { return scene.sidewalk(rng.chance(0.75) ? ObjectClass::Pedestrian : ObjectClass::Barrowlist); }},
      {0.2, [&] { return scene.bus_stop(); }},
  }};
  double total = 0;
  for (const auto& m : mix) total += m.weight;
  for (int attempt = 0; attempt < 40 * req.count && static_cast<int>(scene.actors().size()) < req.count;
       ++attempt) {
    double u = rng.uniform(0.0, total);
    for (const auto& m : mix) {
      if (u < m.weight) {
        m.spawn();
        break;
      }
      u -= m.weight;
    }
  }
  auto& actors = scene.actors();
  if (static_cast<int>(actors.size()) > req.count) actors.resize(static_cast<size_t>(std::max(req.count, 0)));
  return actors;
}

}  // namespace covlm::synth
