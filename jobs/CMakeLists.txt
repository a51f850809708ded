# vabs_jobs: the job kinds and the models they train. libtorch enters the build here and only
# here: no header outside jobs/ includes torch, and the torch includes stay in the few .cc
# files that need them (one translation unit with torch/torch.h costs ≈ 19 s and 1.3 GB).
# Torch_DIR may point at another libtorch (e.g. a CUDA build on a cluster): deploy/build.sh
# passes it through.
find_package(Torch REQUIRED)
find_package(PkgConfig REQUIRED)
# oneDNN, the library libtorch's CPU convolutions run on (Debian's libtorch links the same
# libdnnl.so.2): the folded inference path calls it directly (models/dnnl_conv.cc).
find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
find_library(DNNL_LIBRARY dnnl)
if(NOT DNNL_INCLUDE_DIR OR NOT DNNL_LIBRARY)
  message(FATAL_ERROR "oneDNN not found: install libdnnl-dev (deploy/install_deps.sh does)")
endif()
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)

# vabs_jobs_data: the dataset side without torch (shards, class reductions, coarse labels, the
# model-file envelope, the sample pool, photometric augmentation), for the tests and tools that need no network.
add_library(vabs_jobs_data STATIC
  sample_pool.cc
  dataset/shard.cc
  dataset/annotation.cc
  dataset/coarse_labels.cc
  models/checkpoint.cc
  models/photometric.cc)
target_link_libraries(vabs_jobs_data
  PUBLIC vabs_shared vabs_sim
  PRIVATE PkgConfig::ZSTD nlohmann_json::nlohmann_json ${OpenCV_LIBS})
target_include_directories(vabs_jobs_data PRIVATE ${OpenCV_INCLUDE_DIRS})

add_library(vabs_jobs STATIC
  job.cc
  commands.cc
  collect.cc
  abstract.cc
  evaluate.cc
  models/perception_config.cc
  models/perception_metrics.cc
  models/invariant_linear.cc
  perception_frames.cc
  perception_bench.cc
  perception_commands.cc
  dataset_commands.cc
  # torch from here on
  policy.cc
  train_policy.cc
  train_perception.cc
  models/cilrs.cc
  models/perception.cc
  models/perception_net.cc
  models/perception_trainer.cc
  models/torch_util.cc
  models/dnnl_conv.cc)
add_library(vabs::jobs ALIAS vabs_jobs)
target_link_libraries(vabs_jobs
  PUBLIC vabs_shared vabs_sim vabs_jobs_data
  PRIVATE ${TORCH_LIBRARIES} ${DNNL_LIBRARY} PkgConfig::ZSTD nlohmann_json::nlohmann_json
          ${OpenCV_LIBS})
target_include_directories(vabs_jobs PRIVATE ${OpenCV_INCLUDE_DIRS} ${DNNL_INCLUDE_DIR})
# Debian's TorchConfig adds -D_GLIBCXX_USE_CXX11_ABI=1 and its include dirs through the target.
