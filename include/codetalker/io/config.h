// CodeTalker's YAML configs (config/<dataset>/{stage1,stage2,demo}.yaml).
//
// As the original base/config.py (load_cfg_from_cfg_file) does, the keys of all
// top-level sections (DATA, LOSS, NETWORK, VQuantizer, PREDICTOR, TRAIN,
// Distributed, TEST, DEMO, ...) are flattened into one key space; unlike the
// original, a key present in two sections is an error naming both. Values keep
// the type PyYAML's safe_load gives them (YAML 1.1 rules: `1e-3` is a string,
// `1.0e-3` a float, `yes`/`True` booleans, an empty value None).
// Command-line overrides follow merge_cfg_from_list: literal_eval-like
// decoding, then _check_and_coerce_cfg_value_type (same type; any value when
// the current one is None; list <-> tuple). Every error is a FormatError that
// names the file (or "command line") and the key.
//
// Paths. Every key that holds a path (is_path_key: data_root, laplacian_mesh,
// vqvae_pretrained_path, wav2vec2model_path, model_path, weight, resume, save_path,
// save_folder, demo_wav_path, demo_output_path, demo_npy_save_folder) is made absolute when
// it is read, by one rule:
//   - a relative path in a config file is relative to that file's folder, except in the
//     released layout <root>/config/<dataset>/<file>.yaml, where it is relative to <root>
//     (the original runs from the repository root: `data_root: ./vocaset/`);
//   - a relative path given on the command line (an override) is relative to the working
//     directory, as a shell user means it.
// So a config works from any working directory, and a saved config (to_yaml) holds
// absolute paths that mean the same wherever it is copied. wav_path, vertices_path and
// template_file stay relative to data_root (the released loader joins them to it);
// `resume auto` is a word, not a path. as_written() gives the value the file had.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace codetalker::io {

// Value types; IntList/StringList/Any are only used by Config::require.
enum class ConfigType { None, Bool, Int, Float, String, List, Map, IntList, StringList, Any };

struct ConfigValue {
  ConfigType type = ConfigType::None;
  bool b = false;
  int64_t i = 0;
  double f = 0.0;
  std::string s;
  std::vector<ConfigValue> list;                          // List
  std::vector<std::pair<std::string, ConfigValue>> map;   // Map, in file order

  static ConfigValue none() { return {}; }
  static ConfigValue of_bool(bool v);
  static ConfigValue of_int(int64_t v);
  static ConfigValue of_float(double v);
  static ConfigValue of_string(std::string v);
  static ConfigValue of_list(std::vector<ConfigValue> v);

  bool operator==(const ConfigValue& o) const;
  bool operator!=(const ConfigValue& o) const { return !(*this == o); }
  // Python-like rendering for messages: None, True, 3, 0.0001, 'text', [0, 1].
  std::string repr() const;
};

// Python type name ("NoneType", "bool", "int", "float", "str", "list", "dict").
const char* config_type_name(ConfigType t);

// ast.literal_eval subset used for overrides: None/True/False, ints (incl.
// 0x/0o/0b, underscores), floats, quoted strings (with escapes, r/u prefixes,
// adjacent concatenation), lists, tuples (as lists), dicts. Returns nullopt
// where literal_eval raises ValueError/SyntaxError (the caller keeps the raw
// string); throws Error for literals we cannot represent (int beyond int64).
std::optional<ConfigValue> parse_python_literal(const std::string& text);

// PyYAML (YAML 1.1) resolution of a plain scalar: null/bool/int/float/str.
ConfigValue resolve_yaml_scalar(const std::string& text);
// Whether a plain scalar has YAML 1.1's int form, whatever its size (one beyond 64 bits
// resolves to a string above; the loader refuses it).
bool is_yaml_int(const std::string& text);

class Config {
 public:
  // Bounds for untrusted input (FormatError beyond them).
  static constexpr size_t kMaxBytes = size_t(1) << 20;
  static constexpr int kMaxDepth = 32;
  static constexpr size_t kMaxNodes = 100000;

  Config() = default;
  static Config load(const std::string& path);
  // `name` is used in messages in place of a file name.
  static Config from_string(const std::string& text, const std::string& name);

  bool has(const std::string& key) const;
  bool is_null(const std::string& key) const;     // missing keys throw
  std::vector<std::string> keys() const;          // file order
  const ConfigValue& get(const std::string& key) const;
  const std::string& section_of(const std::string& key) const;
  const std::string& source() const { return source_; }

  // The keys that hold paths (see the file comment).
  static bool is_path_key(const std::string& key);
  // The folder relative paths of the config file `file` are relative to (absolute).
  static std::string path_base(const std::string& file);
  // The value of `key` as the file or override wrote it (a path before it was made absolute).
  const ConfigValue& as_written(const std::string& key) const;
  // Every path value inside folder `from` moves to the same place inside `to` (both absolute
  // or relative to the working directory): a dataset copied elsewhere, all its paths with it.
  void rebase_paths(const std::string& from, const std::string& to);

  // Typed getters: throw FormatError naming the source and key when the key is
  // missing or has another type. get_double accepts ints. get_string_list
  // splits a string on whitespace (train_subjects) or takes a list of strings;
  // get_int_list takes a list of ints or a single int.
  int64_t get_int(const std::string& key) const;
  double get_double(const std::string& key) const;
  bool get_bool(const std::string& key) const;
  std::string get_string(const std::string& key) const;
  std::vector<std::string> get_string_list(const std::string& key) const;
  std::vector<int64_t> get_int_list(const std::string& key) const;
  // Defaults apply when the key is missing or None; a wrong type still throws.
  int64_t get_int(const std::string& key, int64_t def) const;
  double get_double(const std::string& key, double def) const;
  bool get_bool(const std::string& key, bool def) const;
  std::string get_string(const std::string& key, const std::string& def) const;

  // One override, `value` decoded and type-checked as merge_cfg_from_list does.
  // A dotted key ("TRAIN.base_lr") uses its last component, as the original.
  void set(const std::string& key, const std::string& value);
  // Replaces a value without coercion (programmatic use); adds it if absent.
  void set_value(const std::string& key, ConfigValue v, const std::string& section = "EXTRA");
  // `KEY VALUE ...` (opts from the command line); odd count or unknown key -> error.
  void merge_overrides(const std::vector<std::string>& tokens);

  // Declares a key later code uses (e.g. max_steps, dropout) with its type and
  // default: added when absent; when present, its value must have `type` (or be
  // None). Overrides of a declared key must match the declared type (ints are
  // accepted for Float and converted).
  void declare(const std::string& key, ConfigType type, ConfigValue def,
               const std::string& section = "EXTRA");

  // Validation for model code: throws "<file>: key 'hidden_size' must be an
  // integer, got '1e3'" (or "... is missing"). Float accepts ints; StringList
  // accepts a string or a list of strings; IntList a list of ints.
  void require(const std::string& key, ConfigType type, bool nullable = false) const;

  // YAML in the sectioned layout (sections and keys in their original order).
  std::string to_yaml() const;
  void save(const std::string& path) const;  // atomic

 private:
  struct Entry {
    std::string section;
    ConfigValue value;
    std::string origin;  // file name, "command line" or "default"
    std::optional<ConfigType> declared;
    std::optional<ConfigValue> written;  // a path's value before it was made absolute
  };
  // Makes `e`'s value absolute against `base` when it is a relative path (is_path_key).
  static void resolve_path(const std::string& key, Entry& e, const std::string& base);
  const Entry& entry(const std::string& key) const;
  [[noreturn]] void type_error(const std::string& key, const char* expected) const;
  std::string suggest(const std::string& key) const;

  std::string source_;
  std::vector<std::string> order_;
  std::map<std::string, Entry> entries_;
};

}  // namespace codetalker::io
