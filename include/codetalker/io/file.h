// Whole-file and memory-mapped reads, and atomic writes.
#pragma once

#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace codetalker::io {

// Reads a whole file; refuses files larger than `max_bytes`.
std::vector<uint8_t> read_file(const std::string& path, uint64_t max_bytes = (uint64_t(1) << 34));

// A memory map of a whole file. The shared_ptr keeps the mapping alive. Read only, or with
// copy_on_write a private writable mapping: writes make private copies of their pages and never
// reach the file (for buffers handed to code that may write them, e.g. model parameters).
struct MappedFile {
  std::shared_ptr<const uint8_t> data;
  uint64_t size = 0;
};
MappedFile map_file(const std::string& path, bool copy_on_write = false);

// Gives back the physical pages wholly inside [p, p + n) when that range lies in a live private
// mapping of map_file(copy_on_write) — for weights a process has loaded but will not read
// (e.g. the stage-I encoder when only animating): they stop counting in its resident memory,
// and a later read maps them again from the page cache with the file's bytes. Pages written
// since the mapping (copy-on-write copies, e.g. weights trained in place) stay (they would
// revert to the file's), as does everything else (heap memory, other mappings).
void release_mapped_pages(const void* p, size_t n);

// Writes a file atomically: `write` fills a temporary file next to `path`,
// which is fsync'ed and renamed over `path` only when `write` returns
// normally. On any exception the temporary is removed and `path` is untouched.
void write_file_atomic(const std::string& path, const std::function<void(std::FILE*)>& write);
void write_file_atomic(const std::string& path, const void* data, size_t size);

// The two halves of write_file_atomic, for writers that need a file name rather than a
// FILE* (e.g. libavformat): creates "<path>.tmp.XXXXXX" (unique, O_EXCL, mode 0666 less the
// umask) and returns its descriptor; commit_temporary renames it over `path` and fsyncs the
// folder (on failure the temporary is removed). Both throw FormatError naming `path`.
int create_temporary_beside(const std::string& path, std::string* tmp);
void commit_temporary(const std::string& tmp, const std::string& path);
// Removes the temporaries an interrupted write left in `dir`: only names of the
// create_temporary_beside pattern ("<name>.tmp.XXXXXX", six letters or digits).
void remove_stale_temporaries(const std::string& dir);

// The outputs of one command, made to appear together on success or not at all. Each output
// (a file or a folder) is written under a staging folder beside its final place
// ("<folder>/.staging.tmp.XXXXXX/<name>": the same name, so extensions and files written beside
// it, e.g. a .glb's speech copy, stay as they are); commit() moves everything staged there into
// place once every output is complete. Without commit (an exception on the way), the destructor
// removes the staging folders and the folders stage() created, so a failed command leaves
// nothing (a process killed meanwhile leaves its hidden ".staging.tmp.*" folder). Usage: stage
// every output first (a bad path fails before any work), write to the staged names, commit() last.
class OutputSet {
 public:
  OutputSet() = default;
  ~OutputSet();
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;

  // Where to write the file or folder `path` (created by the caller there). Creates the missing
  // folders above `path`; FormatError naming `path` when that or the staging folder fails.
  std::string stage(const std::string& path);
  // Moves every staged entry into place: a file replaces one of its name, a folder merges into
  // an existing one. FormatError naming the entry that cannot be moved.
  void commit();
  bool committed() const { return committed_; }

 private:
  struct Staging {
    std::string folder;   // where the outputs go
    std::string staging;  // the staging folder inside it
  };
  std::vector<Staging> stagings_;
  std::vector<std::string> created_;  // folders stage() created, outermost first
  bool committed_ = false;
};

}  // namespace codetalker::io
