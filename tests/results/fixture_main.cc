// vabs_results_fixture OUT.db [--cilrs-seeds N]: writes the results tests' fixture study.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "results/db.h"
#include "study_fixture.h"

int main(int argc, char** argv) {
  if (argc != 2 && !(argc == 4 && std::strcmp(argv[2], "--cilrs-seeds") == 0)) {
    std::fprintf(stderr, "usage: vabs_results_fixture OUT.db [--cilrs-seeds N]\n");
    return 2;
  }
  auto db = vabs::results::Db::Open(argv[1]);
  if (!db.ok()) {
    std::fprintf(stderr, "%s\n", db.status().ToString().c_str());
    return 1;
  }
  const int seeds = argc == 4 ? std::atoi(argv[3]) : 5;
  vabs::Status s = vabs::results::testing::WriteFixtureStudy(**db, seeds);
  // Leave one self-contained file (no -wal / -shm), so a test may rename it over another.
  if (s.ok()) s = (*db)->Exec("PRAGMA journal_mode=DELETE");
  if (!s.ok()) {
    std::fprintf(stderr, "%s\n", s.ToString().c_str());
    return 1;
  }
  return 0;
}
