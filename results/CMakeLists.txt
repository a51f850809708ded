# vabs_results: the SQLite study file (schema, migrations), statistics and reports.
add_library(vabs_results STATIC
  db.cc
  schema.cc
  views.cc
  state_store.cc
  study_status.cc
  study_queries.cc
  statistics.cc
  schedule.cc
  report.cc
  report_tables.cc
  report_table2.cc
  report_comparison.cc
  report_text.cc
  report_html.cc
  dashboard.cc
  cost_table.cc
  progress.cc
  commands.cc)
add_library(vabs::results ALIAS vabs_results)
target_link_libraries(vabs_results PUBLIC vabs_shared nlohmann_json::nlohmann_json
                      PRIVATE SQLite::SQLite3 Threads::Threads)
# cpp-httplib (dashboard): Debian ships it as a compiled library with a pkg-config file and
# no CMake package.
if(TARGET httplib::httplib)
  target_link_libraries(vabs_results PRIVATE httplib::httplib)
else()
  pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
  target_link_libraries(vabs_results PRIVATE PkgConfig::HTTPLIB)
endif()
