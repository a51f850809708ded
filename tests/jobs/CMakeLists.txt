# jobs_tests: datasets, annotation models, the policy and the closed-loop evaluation.
find_package(Torch REQUIRED)
add_executable(jobs_policy_tests policy_test.cc folded_conv_test.cc)
target_link_libraries(jobs_policy_tests PRIVATE vabs_jobs vabs_sim ${TORCH_LIBRARIES}
                      vabs_pinned_gtest_main)
# The policy pipeline's tests train for real (seconds to a minute each): label "slow"; the
# net's reference tests are "unit".
gtest_discover_tests(jobs_policy_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-PolicyPipeline.*"
                     PROPERTIES LABELS unit)
gtest_discover_tests(jobs_policy_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "PolicyPipeline.*"
                     PROPERTIES LABELS slow TIMEOUT 600)

# jobs_data_tests: the dataset side without torch — shards, class reductions, coarse labels,
# the model-file envelope and the sample pool (seconds).
add_executable(jobs_data_tests
  shard_test.cc
  annotation_test.cc
  coarse_labels_test.cc
  checkpoint_test.cc
  photometric_test.cc
  sample_pool_test.cc)
target_link_libraries(jobs_data_tests PRIVATE vabs_jobs_data vabs_sim GTest::gtest_main)
# The fuzz corpus holds a version 1 shard that the reader must still accept.
target_compile_definitions(jobs_data_tests PRIVATE VABS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(jobs_data_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)

# Perception models: overfitting, determinism, model file, Hybrid painting, metrics (seconds).
add_executable(jobs_perception_tests perception_test.cc)
target_link_libraries(jobs_perception_tests PRIVATE vabs_jobs vabs_sim ${TORCH_LIBRARIES}
  vabs_pinned_gtest_main)
gtest_discover_tests(jobs_perception_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)

# The job kinds' outputs on a tiny fixed pipeline, pinned by hash (seconds).
add_executable(jobs_golden_tests golden_test.cc)
target_link_libraries(jobs_golden_tests PRIVATE vabs_jobs vabs_sim nlohmann_json::nlohmann_json
  vabs_pinned_gtest_main)
gtest_discover_tests(jobs_golden_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
