# Test suites, one gtest binary per module, all through CTest. Every test carries exactly one
# of the labels "unit" (in process, fast), "e2e" (real processes) and "slow" (in process,
# seconds to minutes); docs/testing.md says how to run each set and how long it takes.
# The main of the test programs that run torch in process: BLAS kernels pinned as in vabs.
add_library(vabs_pinned_gtest_main STATIC pinned_gtest_main.cc)
target_link_libraries(vabs_pinned_gtest_main PUBLIC GTest::gtest vabs_shared)

add_subdirectory(shared)
add_subdirectory(sim)
add_subdirectory(results)
add_subdirectory(jobs)
add_subdirectory(browser)
add_subdirectory(curve)
add_subdirectory(deploy)
add_subdirectory(coordinator)
add_subdirectory(worker)
add_subdirectory(e2e)
add_subdirectory(layering)
add_subdirectory(cli)

# Every test carries exactly one of unit, e2e and slow.
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME test_labels
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_labels.py
                 ${CMAKE_CTEST_COMMAND} ${CMAKE_BINARY_DIR})
set_tests_properties(test_labels PROPERTIES LABELS unit TIMEOUT 60)
