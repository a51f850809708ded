# The workers: an Indexed Job, one long-lived `vabs worker` per index pulling jobs from the
# coordinator Service (JOB_COMPLETION_INDEX is set by Kubernetes). A worker exits 0 when the
# coordinator says the study is over, so the Job completes with the study. On eviction or
# preemption the pod gets SIGTERM first: the worker sends RELEASE and its job is requeued
# without counting a failure (terminationGracePeriodSeconds gives it the time).
apiVersion: batch/v1
kind: Job
metadata:
  name: vabs-workers
  labels:
    app.kubernetes.io/name: vabs
    app.kubernetes.io/component: worker
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 8
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vabs
        app.kubernetes.io/component: worker
    spec:
      restartPolicy: OnFailure
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: worker
          image: vabs:0.1.0
          args:
            - worker
            - --connect
            - tcp://vabs-coordinator:5555
            - --threads
            - "2"
            - --curve-secret
            - /etc/vabs/keys/worker.secret
            - --server-key
            - /etc/vabs/keys/coordinator.pub
          env:
            # The job's thread pools get --threads; BLAS stays single-threaded (docs/benchmarks.md).
            - name: OPENBLAS_NUM_THREADS
              value: "1"
            - name: OMP_NUM_THREADS
              value: "2"
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              memory: 8Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - name: keys
              mountPath: /etc/vabs/keys
              readOnly: true
            - name: store
              mountPath: /mnt/vabs-store
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: keys
          secret:
            secretName: vabs-worker-keys
            defaultMode: 0400
        - name: store
          persistentVolumeClaim:
            claimName: vabs-store
        - name: tmp
          emptyDir: {}
