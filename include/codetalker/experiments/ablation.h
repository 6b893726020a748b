// `codetalker ablate`: the supplement's experiments as normal training runs.
//
//   table 2   stage I with and without InstanceNorm: reconstruction error on the
//             test split, and the downstream stage-II LVE/FDD/MVE
//   table 3   CodeTalker (regression) against the cross-entropy decoder
//             (PREDICTOR.decoder ce) with the loss variants λ·CE, λ·CE + L_reg,
//             λ·CE + L_reg + L_motion; stage I shared
//   codebook  a sweep over P (quant_factor), H (face_quan_num), N (n_embed):
//             reconstruction error, codebook perplexity/usage, stage-II LVE
//
// Every variant is a run folder OUT/<variant>/{stage1,stage2}/ holding the config
// (config.yaml, readable by `codetalker train --config`), model/model.pth.tar,
// train_log.jsonl, the test-split outputs (result/) and metrics.json. Variants
// with equal configs share one folder (the default configuration "base" serves
// Table 2's "with IN" row, Table 3's CodeTalker row and the codebook grid's
// default point). A finished run is reused, an interrupted one resumed; a variant
// that fails is reported in its row and the others still run. Every config is
// built and checked (model construction, data layout, sequence lengths,
// regions) before any training starts.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace codetalker::experiments {

enum class AblationTable { Table2, Table3, Codebook };
const char* table_name(AblationTable t);          // "table2", "table3", "codebook"
// "2", "3", "codebook", "all" (also "table2", ...) → the tables; Error otherwise.
std::vector<AblationTable> parse_tables(const std::string& s);

// The codebook grid: the values swept per axis. An empty axis keeps the config's value.
struct CodebookGrid {
  std::vector<int64_t> P, H, N;  // quant_factor, face_quan_num, n_embed
  bool star = true;  // true: one axis at a time around the config's values; false: cartesian product
};
// "P=0,1,2 H=4,8 N=16,64" (cartesian product; axes separated by spaces or ';',
// an axis left out stays at the config value) or "" (the default star grid:
// P 0/1/2, H ÷2/×2, N ÷4/×4 around the config's values). Error naming the grid otherwise.
CodebookGrid parse_codebook_grid(const std::string& spec);

// The dataset a root holds, from its template mesh: synth_face.ply → "synth",
// BIWI.ply → "BIWI", FLAME_sample.ply → "vocaset"; Error naming the root otherwise
// (or when it does not exist).
std::string detect_dataset(const std::string& data_root);

struct AblationOptions {
  std::vector<AblationTable> tables;
  std::string data_root;                     // dataset root (vertices_npy/, wav/, templates.pkl, regions/)
  std::string dataset;                       // "vocaset", "BIWI" or "synth": which published numbers apply
  std::string stage1_config, stage2_config;  // base configs (config/<dataset>/stage{1,2}.yaml)
  std::string out;
  int64_t epochs_stage1 = 0, epochs_stage2 = 0;  // > 0: override the configs' epochs
  bool quick = false;                        // tiny sizes, 600 steps a stage
  std::string grid;                          // codebook grid (parse_codebook_grid); "" = default
  // KEY VALUE pairs applied to every variant, to each stage config that has the key
  // (a key neither has is an error), after the --quick sizes and before the variant's own keys.
  std::vector<std::string> overrides;
  bool quiet = false;
};

// One stage's outcome.
struct StageOutcome {
  std::string state;  // "trained", "resumed", "reused", "skipped", "failed", "" (not part of the variant)
  std::string error;  // failed: the message; skipped: why
  std::map<std::string, double> metrics;  // raw values (see metrics.json)
};

struct VariantResult {
  std::string name;   // folder under OUT
  std::string label;  // row label
  std::map<std::string, std::string> params;  // what distinguishes it (IN, P, H, N, decoder, weights)
  std::string stage1_dir, stage2_dir;  // run folders (stage1_dir may belong to another variant)
  StageOutcome stage1, stage2;
  // Non-empty: its outputs do not move (eval::motionless), so its numbers measure nothing;
  // the row's status says so instead of "ok".
  std::string degenerate;
  bool failed() const { return stage1.state == "failed" || stage2.state == "failed"; }
};

struct TableResult {
  AblationTable table;
  std::vector<VariantResult> rows;
  std::vector<std::string> files;  // written
};

struct AblationReport {
  std::vector<TableResult> tables;
  int64_t stage_runs_trained = 0;  // stages trained or resumed in this call (0 when everything was reused)
  int64_t failed_variants = 0;
  int64_t degenerate_variants = 0;
};

// Validates everything (throws Error before anything is trained or written when a
// variant's config is inconsistent or the data cannot serve it), then runs the
// variants and writes OUT/<table>.{md,csv} (and the codebook plots) atomically.
AblationReport run_ablation(const AblationOptions& opts);

}  // namespace codetalker::experiments
