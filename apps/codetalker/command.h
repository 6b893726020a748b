// The CLI's subcommands. Each lives in its own cmd_*.cpp and is listed once in
// commands.cpp; a subcommand only parses flags and calls the library.
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <vector>

namespace codetalker::cli {

struct GlobalOptions {
  bool quiet = false;
  int threads = 0;
};

struct Command {
  const char* name;
  const char* summary;
  // Declares the flags on `sub` and returns the action to run after parsing.
  std::function<std::function<int()>(CLI::App& sub, const GlobalOptions& globals)> setup;
};

// Every subcommand, in --help order.
const std::vector<Command>& commands();

// Subcommand definitions (one per cmd_*.cpp).
Command selfcheck_command();
Command train_command();
Command test_command();
Command reconstruct_command();
Command predict_command();
Command audio_features_command();
Command eval_command();
Command lipdist_command();
Command prepare_command();
Command codebook_command();
Command render_command();
Command export_command();
Command synth_data_command();
Command bench_command();
Command stream_command();
Command demo_command();
Command pretrain_audio_command();
Command study_command();
Command serve_command();
Command rig_command();

}  // namespace codetalker::cli
