// Subcommand selection through CLI11.
#include "shared/subcommands.h"

#include <CLI/CLI.hpp>
#include <vector>

namespace vabs {

SubcommandChoice ChooseSubcommand(std::span<const Subcommand> commands, int argc, char** argv,
                                  bool help_word) {
  SubcommandChoice choice;
  if (argc < 2) {
    choice.missing = true;
    return choice;
  }
  CLI::App app;
  app.set_help_flag("-h,--help");
  std::vector<CLI::App*> subs;
  for (const Subcommand& c : commands) subs.push_back(app.add_subcommand(c.name, c.help));
  CLI::App* help = help_word ? app.add_subcommand("help")->group("") : nullptr;
  try {
    // CLI11 takes the arguments last first; only the name is its to parse.
    std::vector<std::string> args = {argv[1]};
    app.parse(args);
  } catch (const CLI::CallForHelp&) {
    choice.help = true;
    return choice;
  } catch (const CLI::ParseError&) {
    choice.unknown = argv[1];
    return choice;
  }
  if (help != nullptr && help->parsed()) {
    choice.help = true;
    return choice;
  }
  for (size_t i = 0; i < subs.size(); ++i) {
    if (subs[i]->parsed()) {
      choice.command = &commands[i];
      return choice;
    }
  }
  choice.unknown = argv[1];  // e.g. "--": nothing CLI11 would run
  return choice;
}

int RunSubcommand(const Subcommand& command, const std::string& program, int argc, char** argv) {
  std::string full = program + " " + command.name;
  argv[1] = full.data();
  return command.run(argc - 1, argv + 1);
}

}  // namespace vabs
