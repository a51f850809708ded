# deploy/: the Slurm scripts on a real one-node Slurm, and the Kubernetes manifests.
find_package(Python3 COMPONENTS Interpreter)

# Installs slurm-wlm's daemons + munge if missing (root), runs a cluster in a temp folder,
# submits studies/slurm_test.textproto through deploy/slurm/submit.sh (exit 77 = skipped).
add_test(NAME deploy_slurm_cluster
         COMMAND ${CMAKE_SOURCE_DIR}/deploy/slurm/test_cluster.sh $<TARGET_FILE:vabs>
                 ${CMAKE_SOURCE_DIR}/studies/slurm_test.textproto)
set_tests_properties(deploy_slurm_cluster PROPERTIES
  LABELS "slurm;e2e" TIMEOUT 300 SKIP_RETURN_CODE 77)

# Parses every manifest (python3-yaml) and checks they agree with each other and the binary.
add_test(NAME deploy_k8s_manifests
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/k8s_manifests_test.py
                 --k8s-dir ${CMAKE_SOURCE_DIR}/deploy/k8s --vabs $<TARGET_FILE:vabs>
                 --protoc $<TARGET_FILE:protobuf::protoc> --source-dir ${CMAKE_SOURCE_DIR})
set_tests_properties(deploy_k8s_manifests PROPERTIES LABELS "e2e;deploy" TIMEOUT 60)

# coordinator.sbatch's SIGTERM path (time limit, preemption) as a plain script: the study file
# is saved, the next run resumes from it (no Slurm needed).
add_test(NAME deploy_coordinator_sbatch_signal
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/coordinator_sbatch_signal_test.sh $<TARGET_FILE:vabs>)
set_tests_properties(deploy_coordinator_sbatch_signal PROPERTIES LABELS "deploy;e2e" TIMEOUT 120)
