# The study spec the coordinator serves, mounted at /etc/vabs/study/study.textproto.
# Replace the data with your own study, or create it from a file instead:
#   kubectl create configmap vabs-study --from-file=study.textproto=studies/quick.textproto
apiVersion: v1
kind: ConfigMap
metadata:
  name: vabs-study
  labels:
    app.kubernetes.io/name: vabs
data:
  study.textproto: |
    # A small synthetic study (the DAG shape of a real one, every job a short SLEEP): a
    # smoke test of the deployment. Same text as studies/slurm_test.textproto.
    name: "slurm_test"
    seed: 2020
    collect { town: "Town01" weathers: [1] control_frames: 100 perception_images: 20 }
    evaluate { town: "Town02" weathers: [10] routes: 2 repetitions: 1 }
    densities: [EMPTY]
    training_seeds: [1, 2]
    policy { backbone: "resnet_small" iterations: 10 batch: 8 }
    variant { name: "rgb" rgb {} }
    variant { name: "priv6" privileged { classes: SIX } }
    synthetic { kind: SLEEP sleep_ms: 200 }
