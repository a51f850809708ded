# vabs_shared: protobuf schema, Status/Result, RNG, hashing, logging, text-proto loading.
set(VABS_PROTOS
  proto/common.proto
  proto/study.proto
  proto/job.proto
  proto/protocol.proto)

set(VABS_PROTO_SRCS)
set(VABS_PROTO_HDRS)
foreach(p ${VABS_PROTOS})
  get_filename_component(name ${p} NAME_WE)
  set(src ${CMAKE_BINARY_DIR}/shared/proto/${name}.pb.cc)
  set(hdr ${CMAKE_BINARY_DIR}/shared/proto/${name}.pb.h)
  add_custom_command(
    OUTPUT ${src} ${hdr}
    COMMAND protobuf::protoc --cpp_out=${CMAKE_BINARY_DIR} -I ${CMAKE_SOURCE_DIR}
            ${CMAKE_SOURCE_DIR}/shared/${p}
    DEPENDS ${CMAKE_SOURCE_DIR}/shared/${p}
    COMMENT "protoc ${p}")
  list(APPEND VABS_PROTO_SRCS ${src})
  list(APPEND VABS_PROTO_HDRS ${hdr})
endforeach()

add_library(vabs_proto STATIC ${VABS_PROTO_SRCS})
target_include_directories(vabs_proto PUBLIC ${CMAKE_BINARY_DIR})
target_link_libraries(vabs_proto PUBLIC protobuf::libprotobuf)
target_compile_options(vabs_proto PRIVATE -w)

add_library(vabs_shared STATIC
  status.cc
  hash.cc
  log.cc
  textproto.cc
  job_kinds.cc
  job_key.cc
  subprocess.cc
  subcommands.cc
  blas_kernels.cc)
add_library(vabs::shared ALIAS vabs_shared)
target_include_directories(vabs_shared PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(vabs_shared PUBLIC vabs_proto Threads::Threads PRIVATE CLI11::CLI11)
# Orchestrator: wire codec (protobuf envelopes, no sockets) and artifact store.
target_sources(vabs_shared PRIVATE wire.cc artifact_store.cc)

# vabs_transport: the ZeroMQ side of shared/, for the processes that talk over sockets
# (coordinator, worker, the dispatch bench): CURVE key files with libzmq's Z85 codec and the
# client half of a CURVE socket. libzmq enters the build here; the simulator and the results
# library do not link it.
add_library(vabs_transport STATIC
  curve_keys.cc
  curve_client.cc)
add_library(vabs::transport ALIAS vabs_transport)
target_link_libraries(vabs_transport PUBLIC vabs_shared PkgConfig::ZMQ)


configure_file(version.cc.in ${CMAKE_BINARY_DIR}/shared/version.cc @ONLY)
target_sources(vabs_shared PRIVATE ${CMAKE_BINARY_DIR}/shared/version.cc)
