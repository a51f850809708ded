# The vabs binary. Thin: every subcommand lives in the library that owns it.
add_executable(vabs main.cc)
target_link_libraries(vabs PRIVATE vabs_coordinator vabs_worker vabs_results vabs_sim_tools vabs_bench vabs_jobs vabs_shared)
set_target_properties(vabs PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# The coordinator alone (cli/coordinator_main.cc): no libtorch, OpenCV or simulator in the
# process. tests/layering checks what it links.
add_executable(vabs-coordinator coordinator_main.cc)
target_link_libraries(vabs-coordinator PRIVATE vabs_coordinator vabs_results vabs_shared)
set_target_properties(vabs-coordinator PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
