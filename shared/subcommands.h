// Git-style subcommands (`vabs NAME ...`, `vabs bench NAME ...`): which one argv[1] names,
// chosen by CLI11, and running it with the rest of the command line for its own parser.
#pragma once

#include <span>
#include <string>

namespace vabs {

// One subcommand: its name, its entry point (returns the process exit code) and a line of help.
struct Subcommand {
  const char* name;
  int (*run)(int argc, char** argv);
  const char* help;
};

// What argv[1] asks for.
struct SubcommandChoice {
  const Subcommand* command = nullptr;  // the subcommand named, if one is
  bool help = false;                    // -h, --help (or "help")
  bool missing = false;                 // no argv[1]
  std::string unknown;                  // argv[1] when it names nothing above
};

// Parses argv[1] (only) with a CLI11 app that has one subcommand per entry of `commands`, the
// -h / --help flag and, when `help_word`, a hidden "help" subcommand. The arguments after it
// are left alone: each subcommand parses its own.
SubcommandChoice ChooseSubcommand(std::span<const Subcommand> commands, int argc, char** argv,
                                  bool help_word = true);

// Runs `command` on argv[1..]: it sees argv[0] = "<program> <name>" (so that its usage line
// names it so) and the arguments after the name. Returns its exit code.
int RunSubcommand(const Subcommand& command, const std::string& program, int argc, char** argv);

}  // namespace vabs
