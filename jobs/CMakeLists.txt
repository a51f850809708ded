# vabs_jobs: the job kinds and the models they train.
add_library(vabs_jobs STATIC
  job.cc)
add_library(vabs::jobs ALIAS vabs_jobs)
target_link_libraries(vabs_jobs PUBLIC vabs_shared PRIVATE vabs_sim)
