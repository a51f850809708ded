// `vabs sim render` and `vabs sim video`, implemented by the renderer (sim/render_commands.cc),
// and the episode flags every `vabs sim` command shares.
#pragma once

#include <cstdint>
#include <string>

namespace CLI {
class App;
}

namespace vabs::sim {

// Which episode a command drives: one set of defaults for episode, render, video and map.
struct EpisodeFlags {
  std::string town = "Town02";
  std::string density = "regular";
  int route = 0;
  uint64_t seed = 0;
  std::string agent = "expert";
};

// Adds --town, --density, --route, --seed (and --agent unless `with_agent` is false), with
// their ranges and defaults shown in --help.
void AddEpisodeFlags(CLI::App& app, EpisodeFlags& flags, bool with_agent = true);

// Parses the command line: -1 to go on, else the exit code (0 after --help, 2 for a bad flag
// or value, with CLI11's message naming it).
int ParseFlags(CLI::App& app, int argc, char** argv);

// Return the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunSimRenderCommand(int argc, char** argv);
int RunSimVideoCommand(int argc, char** argv);
// `vabs sim weathers` (sim/weather_commands.cc).
int RunSimWeathersCommand(int argc, char** argv);

}  // namespace vabs::sim
