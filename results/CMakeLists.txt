# vabs_results: the SQLite study file (schema, migrations), statistics and reports.
add_library(vabs_results STATIC
  db.cc
  schema.cc
  commands.cc)
add_library(vabs::results ALIAS vabs_results)
target_link_libraries(vabs_results PUBLIC vabs_shared PRIVATE SQLite::SQLite3 nlohmann_json::nlohmann_json)
