# jobs_tests: datasets, annotation models, the policy and the closed-loop evaluation.
find_package(Torch REQUIRED)
add_executable(jobs_policy_tests policy_test.cc)
target_link_libraries(jobs_policy_tests PRIVATE vabs_jobs vabs_sim ${TORCH_LIBRARIES} GTest::gtest_main)
gtest_discover_tests(jobs_policy_tests DISCOVERY_TIMEOUT 60)
