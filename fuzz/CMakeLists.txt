# libFuzzer targets, one per decoder of untrusted bytes. Configure a separate build
# with clang: fuzz/run_all.sh does it, or
#   cmake -S . -B build-fuzz -G Ninja -DVABS_FUZZ=ON -DVABS_BUILD_TESTS=OFF \
#         -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++
# Each target runs as `build-fuzz/fuzz/<target> fuzz/corpus/<target>` (seed corpus committed).
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "VABS_FUZZ=ON needs clang (libFuzzer): "
                      "-DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++")
endif()

set(VABS_FUZZ_FLAGS -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
# Instrument the code under test too, so coverage guides the fuzzer into the decoders.
target_compile_options(vabs_shared PRIVATE ${VABS_FUZZ_FLAGS})
target_link_options(vabs_shared INTERFACE -fsanitize=address,undefined)
target_compile_options(vabs_transport PRIVATE ${VABS_FUZZ_FLAGS})

set(VABS_FUZZ_TARGETS
  fuzz_study_textproto   # shared/textproto.h ParseTextProto into a StudySpec
  fuzz_key_files         # shared/curve_keys.h key files, allow-lists, Z85
  fuzz_envelope          # shared/wire.h DecodeEnvelope (every ZeroMQ frame a peer sends)
  fuzz_shard             # jobs/dataset/shard.h DecodeShard (every dataset shard a job reads)
  fuzz_checkpoint)       # jobs/models/checkpoint.h DecodeCheckpoint (every model file)
foreach(target ${VABS_FUZZ_TARGETS})
  add_executable(${target} ${target}.cc)
  target_compile_options(${target} PRIVATE ${VABS_FUZZ_FLAGS})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${target} PRIVATE vabs_shared)
endforeach()
# The jobs' decoders are compiled into their targets from source (instrumented, and without
# torch or the simulator, which vabs_jobs would bring).
pkg_check_modules(FUZZ_ZSTD REQUIRED IMPORTED_TARGET libzstd)
target_sources(fuzz_shard PRIVATE ${VABS_SOURCE_DIR}/jobs/dataset/shard.cc)
target_link_libraries(fuzz_shard PRIVATE PkgConfig::FUZZ_ZSTD nlohmann_json::nlohmann_json)
target_sources(fuzz_checkpoint PRIVATE ${VABS_SOURCE_DIR}/jobs/models/checkpoint.cc)
# Key files decode Z85 through libzmq (shared/CMakeLists.txt: vabs_transport).
target_link_libraries(fuzz_key_files PRIVATE vabs_transport)
add_custom_target(fuzz_all DEPENDS ${VABS_FUZZ_TARGETS})
