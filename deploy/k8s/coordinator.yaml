# The coordinator: one pod (Recreate: the study file has one writer, flock-guarded) serving
# the study over a CURVE-encrypted ZeroMQ ROUTER on port 5555, behind a ClusterIP Service.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vabs-coordinator
  labels:
    app.kubernetes.io/name: vabs
    app.kubernetes.io/component: coordinator
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: vabs
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vabs
        app.kubernetes.io/component: coordinator
    spec:
      # SIGTERM first: the coordinator stops with its state committed; a new pod resumes.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: vabs:0.1.0
          args:
            - coordinator
            - /etc/vabs/study/study.textproto
            - --db
            - /var/lib/vabs/db/study.db
            - --store
            - /mnt/vabs-store
            - --bind
            - tcp://0.0.0.0:5555
            - --curve-secret
            - /etc/vabs/keys/coordinator.secret
            - --allow-list
            - /etc/vabs/keys/allowed_workers
          ports:
            - name: zmq
              containerPort: 5555
              protocol: TCP
          readinessProbe:
            tcpSocket:
              port: zmq
            periodSeconds: 5
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - name: study
              mountPath: /etc/vabs/study
              readOnly: true
            - name: keys
              mountPath: /etc/vabs/keys
              readOnly: true
            - name: store
              mountPath: /mnt/vabs-store
            - name: db
              mountPath: /var/lib/vabs/db
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: study
          configMap:
            name: vabs-study
        - name: keys
          secret:
            secretName: vabs-coordinator-keys
            defaultMode: 0400
        - name: store
          persistentVolumeClaim:
            claimName: vabs-store
        - name: db
          persistentVolumeClaim:
            claimName: vabs-coordinator-db
        - name: tmp
          emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: vabs-coordinator
  labels:
    app.kubernetes.io/name: vabs
    app.kubernetes.io/component: coordinator
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: vabs
    app.kubernetes.io/component: coordinator
  ports:
    - name: zmq
      port: 5555
      targetPort: zmq
      protocol: TCP
