// The user study's database (SQLite, WAL journal, synchronous=FULL): every
// participant with their pair order and left/right placement, every play and
// answer with timestamps, start and finish times. Each call is one
// transaction, committed before it returns, so an acknowledged answer
// survives the process being killed. The study's rules live here (the HTTP
// layer only translates): at most max_plays plays per video, answers only
// after both videos of the pair were played, one answer per participant, pair
// and question, finishing only when everything is answered.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "codetalker/serve/secret.h"
#include "codetalker/serve/study.h"

struct sqlite3;

namespace codetalker::serve {

enum class Side { Left, Right };
const char* side_name(Side s);                       // "left" / "right"
std::optional<Side> parse_side(const std::string& s);  // exact "left" / "right"

// Placement: `swapped` = the left slot shows the pair's b video. Returns the
// video (0 = a, 1 = b) shown on `side`: this is how the analysis undoes it.
int video_on(Side side, bool swapped);

struct Assignment {
  std::string pair;
  bool swapped = false;
};

struct ParticipantState {
  int64_t id = 0;
  std::string token;
  double started_at = 0;
  std::optional<double> finished_at;
  std::string code;                 // completion code once finished
  std::vector<Assignment> order;    // the pairs in the order this participant sees them
  std::map<std::string, std::array<int, 2>> plays;    // pair -> plays of [left, right]
  std::map<std::string, std::vector<int>> answers;    // pair -> per question: -1 none, 0 left, 1 right
};

enum class Status {
  Ok,
  UnknownParticipant,  // 404
  UnknownPair,         // 404
  BadQuestion,         // 400
  PlayLimit,           // 429
  AlreadyAnswered,     // 409
  AlreadyFinished,     // 409
  NotPlayed,           // 412: both videos must be played first
  Incomplete,          // 412: finish before every question was answered
  Full,                // 503: the participant limit is reached
};

struct Result {
  Status status = Status::Ok;
  std::string message;
  int plays_left = 0;  // record_play: what is left for that video
  std::string code;    // finish
  bool ok() const { return status == Status::Ok; }
};

// 128-bit participant token (32 lower-case hex digits) and completion codes, from
// secret.h's generator.
std::string random_token();
bool valid_token(const std::string& s);  // 32 lower-case hex digits

// One analysis row per answer, placement kept as shown.
struct AnswerRecord {
  int64_t participant = 0;
  std::string pair;
  int question = 0;
  Side side = Side::Left;  // what the participant clicked
  bool swapped = false;    // the placement they saw
  double at = 0;
};
struct ParticipantRecord {
  int64_t id = 0;
  double started_at = 0;
  std::optional<double> finished_at;
};
struct StudyData {
  std::vector<ParticipantRecord> participants;
  std::vector<AnswerRecord> answers;
};

class StudyStore {
 public:
  struct Options {
    std::function<double()> clock;     // seconds since the epoch (default: system clock)
    int64_t max_participants = 100000;
    bool read_only = false;            // report: never writes (the database must exist)
  };
  // Opens (or creates) the database. A database created for a different study
  // (pairs, methods, videos or questions changed) is refused: FormatError.
  StudyStore(const Study& study, const std::string& db_path);
  StudyStore(const Study& study, const std::string& db_path, Options options);
  ~StudyStore();
  StudyStore(const StudyStore&) = delete;
  StudyStore& operator=(const StudyStore&) = delete;

  // A new participant: fresh token, random pair order and placement.
  std::optional<ParticipantState> create_participant(const std::string& user_agent, Result* why = nullptr);
  std::optional<ParticipantState> participant(const std::string& token);
  Result record_play(const std::string& token, const std::string& pair, Side side);
  Result record_answer(const std::string& token, const std::string& pair, int question, Side choice);
  Result finish(const std::string& token);

  StudyData data();
  const Study& study() const { return study_; }
  const std::string& path() const { return path_; }

 private:
  double now() const;
  void exec(const char* sql);
  std::optional<ParticipantState> load(const std::string& token);

  Study study_;
  std::string path_;
  Options options_;
  sqlite3* db_ = nullptr;
  std::mutex mutex_;
};

}  // namespace codetalker::serve
