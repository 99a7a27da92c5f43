// Shared test fixtures: generated trees (from the synthetic generator with a fixed seed) in a
// per-process temporary folder, built once per distinct option set and reused by every test.
#pragma once

#include <filesystem>
#include <string>

#include "builder/synth/options.h"

namespace covlm::testing {

// A fresh, empty temporary folder removed at process exit.
std::filesystem::path temp_dir(const std::string& name);

// OUT folder holding V2X-Seq-SPD/ and ground-truth/, generated once per `key` and options.
std::filesystem::path generated_tree(const std::string& key, const synth::SynthOptions& options);

// A work database with the rule stages and offline drafts of generated_tree(key, options), built
// once per key; each call returns a fresh copy in temp_dir(copy_name).
std::filesystem::path drafted_work_db(const std::string& key, const synth::SynthOptions& options,
                                      const std::string& copy_name);

// The release tests' tree: three sequences, two train (0000, 0001) and one val (0003), so train
// can have shuffled controls and val cannot; 80 frames, since shorter sequences end before the
// ego nears the intersection; 640x360 key-frame images, the smallest whose annotated views hold
// every rules-v3 label of a busy frame.
synth::SynthOptions release_tree_options();

// The review tests' tree ("review-sheets" in the tree cache): one sequence of 40 frames with
// 640x384 key-frame images, shared by the sheet, sheet-fit and window tests.
synth::SynthOptions review_tree_options();

// `base` with every convention of the authors' own files on (`covlm synth --conventions
// real`): any test can run on a real-shaped tree through this.
synth::SynthOptions with_real_conventions(synth::SynthOptions base);

// The real-shaped tests' tree: the release tree's options with the real conventions.
synth::SynthOptions real_tree_options();

// Runs the covlm binary with `args` (already quoted as the shell needs), stdout and stderr
// together; `prefix` goes before the binary (e.g. a command that drops privileges).
std::string run_covlm(const std::string& args, int* exit_code, const std::string& prefix = "");

}  // namespace covlm::testing
