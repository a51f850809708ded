// `vabs dataset stats DIR`: what a collected dataset holds — how much the expert drives, stops,
// starts and turns — so a user can see what a policy will learn from before training it.
#include "jobs/dataset_commands.h"

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "jobs/dataset/shard.h"
#include "shared/subcommands.h"
#include "sim/expert.h"
#include "shared/command_line.h"

namespace vabs::jobs {
namespace {

struct Stats {
  int64_t samples = 0;
  std::set<std::pair<uint32_t, uint32_t>> episodes;  // (episode, 0): distinct episodes
  std::map<int, int64_t> by_camera, by_command, by_weather;
  // Speed classes: standing (< 0.5 m/s), slow (< 3 m/s), moving.
  int64_t standing = 0, standing_braking = 0, standing_throttle = 0, slow = 0;
  int64_t braking = 0;  // brake > 0.5
  double speed_sum = 0, throttle_sum = 0, abs_steer_sum = 0;
  int64_t steer_over_0_1 = 0;
  // What the expert reacts to (collect version 9 on; version 1 shards carry none).
  int64_t with_reason = 0;
  std::map<int, int64_t> by_reason, standing_by_reason;
  int64_t lead_within_10 = 0, lead_within_20 = 0;
  int64_t braking_moving = 0;  // brake > 0 at 0.5 m/s or more: slowing down
  // Moving with a lead vehicle 5–20 m ahead: how often and how hard the expert brakes there.
  int64_t lead_5_20_moving = 0, lead_5_20_braking = 0;
  double lead_5_20_brake_sum = 0, lead_5_20_throttle_sum = 0;
};

std::string ReasonName(int r) {
  return sim::ExpertReasonName(static_cast<sim::ExpertReason>(r));
}

void Add(const Sample& s, Stats* st) {
  ++st->samples;
  st->episodes.insert({s.episode, 0});
  ++st->by_camera[static_cast<int>(s.camera)];
  ++st->by_command[s.command];
  ++st->by_weather[s.weather];
  st->speed_sum += s.speed_mps;
  st->throttle_sum += s.throttle;
  st->abs_steer_sum += std::fabs(s.steer);
  st->steer_over_0_1 += std::fabs(s.steer) > 0.1f;
  st->braking += s.brake > 0.5f;
  const bool moving = s.speed_mps >= 0.5f;
  st->braking_moving += moving && s.brake > 0.0f;
  if (s.reason != Sample::kReasonUnknown) {
    ++st->with_reason;
    ++st->by_reason[s.reason];
    if (!moving) ++st->standing_by_reason[s.reason];
    const float g = s.lead_gap_m;
    st->lead_within_10 += g >= 0 && g < 10;
    st->lead_within_20 += g >= 0 && g < 20;
    if (moving && g >= 5 && g < 20) {
      ++st->lead_5_20_moving;
      st->lead_5_20_braking += s.brake > 0.0f;
      st->lead_5_20_brake_sum += s.brake;
      st->lead_5_20_throttle_sum += s.throttle;
    }
  }
  if (s.speed_mps < 0.5f) {
    ++st->standing;
    st->standing_braking += s.brake > 0.5f;
    st->standing_throttle += s.throttle > 0.3f;
  } else if (s.speed_mps < 3.0f) {
    ++st->slow;
  }
}

std::string CommandName(int c) {
  switch (c) {
    case 2:
      return "follow";
    case 3:
      return "left";
    case 4:
      return "right";
    case 5:
      return "straight";
    default:
      return std::to_string(c);
  }
}

std::string CameraName(int c) { return c == 0 ? "centre" : c == 1 ? "left" : "right"; }

// Every sample of every shard of `reader`.
Status CollectStats(const DatasetReader& reader, Stats* st) {
  for (int i = 0; i < reader.num_shards(); ++i) {
    VABS_ASSIGN_OR_RETURN(const std::vector<Sample> shard, reader.ReadShard(i));
    for (const auto& s : shard) Add(s, st);
  }
  return Status::Ok();
}

// `--json`: the statistics as one object.
nlohmann::json StatsJson(const std::string& dir, const DatasetFormat& format, const Stats& st) {
  const double n = std::max<int64_t>(1, st.samples);
  auto share = [&](int64_t k) { return double(k) / n; };
  nlohmann::json doc = {{"dataset", dir},
                        {"width", format.width},
                        {"height", format.height},
                        {"labels", format.labels_kind},
                        {"samples", st.samples},
                        {"episodes", st.episodes.size()},
                        {"mean_speed_mps", st.speed_sum / n},
                        {"mean_throttle", st.throttle_sum / n},
                        {"mean_abs_steer", st.abs_steer_sum / n},
                        {"share_steer_over_0_1", share(st.steer_over_0_1)},
                        {"share_braking", share(st.braking)},
                        {"share_standing", share(st.standing)},
                        {"share_standing_braking", share(st.standing_braking)},
                        {"share_standing_throttle", share(st.standing_throttle)},
                        {"share_slow", share(st.slow)}};
  nlohmann::json cams = nlohmann::json::object(), cmds = nlohmann::json::object(),
                 weathers = nlohmann::json::object();
  for (auto [k, v] : st.by_camera) cams[CameraName(k)] = v;
  for (auto [k, v] : st.by_command) cmds[CommandName(k)] = v;
  for (auto [k, v] : st.by_weather) weathers[std::to_string(k)] = v;
  doc["cameras"] = cams;
  doc["commands"] = cmds;
  doc["weathers"] = weathers;
  if (st.with_reason > 0) {
    const double m = std::max<int64_t>(1, st.lead_5_20_moving);
    nlohmann::json reasons = nlohmann::json::object(), standing = nlohmann::json::object();
    for (auto [k, v] : st.by_reason) reasons[ReasonName(k)] = v;
    for (auto [k, v] : st.standing_by_reason) standing[ReasonName(k)] = v;
    doc["reasons"] = reasons;
    doc["standing_by_reason"] = standing;
    doc["share_lead_within_10m"] = share(st.lead_within_10);
    doc["share_lead_within_20m"] = share(st.lead_within_20);
    doc["share_braking_moving"] = share(st.braking_moving);
    doc["lead_5_20m_moving"] = st.lead_5_20_moving;
    doc["lead_5_20m_share_braking"] = double(st.lead_5_20_braking) / m;
    doc["lead_5_20m_mean_brake"] = st.lead_5_20_brake_sum / m;
    doc["lead_5_20m_mean_throttle"] = st.lead_5_20_throttle_sum / m;
  }
  return doc;
}

// The statistics as text for people.
void PrintStats(const std::string& dir, const DatasetFormat& format, const Stats& st) {
  const double n = std::max<int64_t>(1, st.samples);
  auto share = [&](int64_t k) { return double(k) / n; };
  std::printf("dataset %s: %lld samples of %d×%d (%s), %zu episodes\n", dir.c_str(),
              static_cast<long long>(st.samples), format.width, format.height,
              format.labels_kind.c_str(), st.episodes.size());
  std::printf("  mean speed %.2f m/s, mean throttle %.2f, mean |steer| %.3f (%.1f %% over 0.1)\n",
              st.speed_sum / n, st.throttle_sum / n, st.abs_steer_sum / n,
              100 * share(st.steer_over_0_1));
  std::printf("  standing (< 0.5 m/s) %.1f %%: braking %.1f %%, throttle > 0.3 %.1f %% (starts)\n",
              100 * share(st.standing), 100 * share(st.standing_braking),
              100 * share(st.standing_throttle));
  std::printf("  slow (0.5–3 m/s) %.1f %%, braking overall %.1f %%\n", 100 * share(st.slow),
              100 * share(st.braking));
  if (st.with_reason > 0) {
    std::printf("  slowing down (brake > 0, moving) %.1f %%; a vehicle ahead within 10 m %.1f %%, "
                "within 20 m %.1f %%\n",
                100 * share(st.braking_moving), 100 * share(st.lead_within_10),
                100 * share(st.lead_within_20));
    const double m = std::max<int64_t>(1, st.lead_5_20_moving);
    std::printf("  moving, vehicle 5–20 m ahead: %lld frames, expert brakes in %.1f %% (mean brake "
                "%.3f, throttle %.3f)\n",
                static_cast<long long>(st.lead_5_20_moving), 100.0 * st.lead_5_20_braking / m,
                st.lead_5_20_brake_sum / m, st.lead_5_20_throttle_sum / m);
    std::printf("  standing, by what the expert waits for:");
    for (auto [k, v] : st.standing_by_reason) {
      std::printf(" %s %.1f %%", ReasonName(k).c_str(), 100 * share(v));
    }
    std::printf(" (cruise/turn: a standing start)\n  target speed set by:");
    for (auto [k, v] : st.by_reason) std::printf(" %s %.1f %%", ReasonName(k).c_str(), 100 * share(v));
    std::printf("\n");
  }
  std::printf("  cameras:");
  for (auto [k, v] : st.by_camera) std::printf(" %s %lld", CameraName(k).c_str(), (long long)v);
  std::printf("\n  commands:");
  for (auto [k, v] : st.by_command) std::printf(" %s %lld", CommandName(k).c_str(), (long long)v);
  std::printf("\n  weathers:");
  for (auto [k, v] : st.by_weather) std::printf(" %d: %lld", k, (long long)v);
  std::printf("\n");
}

int RunStats(int argc, char** argv) {
  CLI::App app{"What a dataset holds: samples, episodes, speeds, stops, starts, commands"};
  std::string dir;
  bool json = false;
  app.add_option("dir", dir, "dataset folder (with index.json), e.g. STORE/<collect key>/control")
      ->required();
  app.add_flag("--json", json, "one JSON line");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  auto reader = DatasetReader::Open(dir);
  if (!reader.ok()) {
    std::fprintf(stderr, "vabs dataset stats: %s\n", reader.status().ToString().c_str());
    return reader.status().code() == StatusCode::kNotFound ? 2 : 1;
  }
  Stats st;
  if (Status s = CollectStats(*reader, &st); !s.ok()) {
    std::fprintf(stderr, "vabs dataset stats: %s\n", s.ToString().c_str());
    return 1;
  }
  if (json) {
    std::printf("%s\n", StatsJson(dir, reader->format(), st).dump().c_str());
  } else {
    PrintStats(dir, reader->format(), st);
  }
  return 0;
}

}  // namespace

int RunDatasetCommand(int argc, char** argv) {
  static constexpr Subcommand kCommands[] = {
      {"stats", RunStats, "samples, episodes, speeds, stops, starts and commands of a dataset"}};
  const SubcommandChoice choice = ChooseSubcommand(kCommands, argc, argv, /*help_word=*/false);
  if (choice.missing || choice.help) {
    std::fprintf(choice.help ? stdout : stderr,
                 "usage: vabs dataset stats DIR [--json]\n"
                 "  stats  samples, episodes, speeds, stops, starts and commands of a dataset\n");
    return choice.help ? 0 : 2;
  }
  if (choice.command == nullptr) {
    std::fprintf(stderr, "vabs dataset: unknown subcommand '%s' (try: vabs dataset stats DIR)\n",
                 choice.unknown.c_str());
    return 2;
  }
  return RunSubcommand(*choice.command, "vabs dataset", argc, argv);
}

}  // namespace vabs::jobs
