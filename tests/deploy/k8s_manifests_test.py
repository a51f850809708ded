#!/usr/bin/env python3
"""Checks deploy/k8s: every manifest parses, and the images, ports, secret keys, volume names
and command-line flags agree with each other and with the vabs binary's --help.

usage: k8s_manifests_test.py --k8s-dir DIR --vabs VABS --protoc PROTOC --source-dir SRC
Exit 0 when every check passes; prints one line per failed check and exits 1 otherwise.
"""
import argparse
import glob
import os
import re
import subprocess
import sys

import yaml


errors = []


def check(cond, message):
    if not cond:
        errors.append(message)
    return cond


def load_manifests(k8s_dir):
    docs = []
    for path in sorted(glob.glob(os.path.join(k8s_dir, "*.yaml"))):
        with open(path) as f:
            try:
                for doc in yaml.safe_load_all(f):
                    if doc is not None:
                        docs.append((os.path.basename(path), doc))
            except yaml.YAMLError as e:
                errors.append(f"{path}: not valid YAML: {e}")
    return docs


def pod_spec(doc):
    return doc.get("spec", {}).get("template", {}).get("spec", {})


def help_flags(vabs, command):
    """The --flags `vabs COMMAND --help` lists, or None (an error recorded) when it fails."""
    try:
        out = subprocess.run([vabs, command, "--help"], capture_output=True, text=True,
                             timeout=30)
    except OSError as e:
        errors.append(f"cannot run {vabs}: {e}")
        return None
    if out.returncode != 0:
        errors.append(f"`{vabs} {command} --help` exits {out.returncode}: "
                      f"{(out.stderr or out.stdout).strip()[:300]}")
        return None
    return set(re.findall(r"(--[a-z][a-z0-9-]*)", out.stdout + out.stderr))


def flag_values(args):
    """{"--flag": value} for the "--flag value" pairs of a container's args."""
    values = {}
    for i, a in enumerate(args):
        if a.startswith("--") and i + 1 < len(args) and not args[i + 1].startswith("--"):
            values[a] = args[i + 1]
    return values


def mounted_file(path, container, volumes, by_kind_name):
    """Checks that `path` is a key of the ConfigMap/Secret mounted over its directory."""
    for m in container.get("volumeMounts", []):
        mount = m["mountPath"].rstrip("/")
        if os.path.dirname(path) != mount:
            continue
        vol = volumes.get(m["name"], {})
        if "secret" in vol:
            kind, name = "Secret", vol["secret"]["secretName"]
        elif "configMap" in vol:
            kind, name = "ConfigMap", vol["configMap"]["name"]
        else:
            return check(False, f"{path}: mounted from volume {m['name']}, not a Secret/ConfigMap")
        obj = by_kind_name.get((kind, name))
        if not check(obj is not None, f"{path}: {kind} {name} has no manifest"):
            return False
        keys = set(obj.get("data", {}) or {}) | set(obj.get("stringData", {}) or {})
        return check(os.path.basename(path) in keys,
                     f"{path}: {kind} {name} has no key {os.path.basename(path)} (has {sorted(keys)})")
    return check(False, f"{path}: no volume is mounted at {os.path.dirname(path)}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--k8s-dir", required=True)
    p.add_argument("--vabs", required=True)
    p.add_argument("--protoc", required=True)
    p.add_argument("--source-dir", required=True)
    a = p.parse_args()

    docs = []
    for f, d in load_manifests(a.k8s_dir):
        if d.get("kind") == "Kustomization":
            continue
        if check(isinstance(d, dict) and {"apiVersion", "kind"} <= d.keys() and
                 "name" in d.get("metadata", {}), f"{f}: a document without apiVersion, "
                 "kind and metadata.name"):
            docs.append((f, d))
    by_kind_name = {(d["kind"], d["metadata"]["name"]): d for _, d in docs}
    for f, d in docs:
        check("namespace" not in d["metadata"], f"{f}: {d['kind']} sets a namespace")
    get = lambda kind, name: by_kind_name.get((kind, name))
    coord, svc = get("Deployment", "vabs-coordinator"), get("Service", "vabs-coordinator")
    job, store = get("Job", "vabs-workers"), get("PersistentVolumeClaim", "vabs-store")
    for what, obj in [("Deployment vabs-coordinator", coord), ("Service vabs-coordinator", svc),
                      ("Job vabs-workers", job), ("PVC vabs-store", store),
                      ("ConfigMap vabs-study", get("ConfigMap", "vabs-study"))]:
        check(obj is not None, f"missing {what}")
    if errors:
        return report()

    # Kinds and shapes the issue asks for.
    check(job["spec"].get("completionMode") == "Indexed", "workers Job is not completionMode: Indexed")
    check(coord["spec"].get("replicas") == 1, "coordinator Deployment must have 1 replica")
    check(coord["spec"].get("strategy", {}).get("type") == "Recreate",
          "coordinator Deployment must use strategy Recreate (one study file writer)")
    check("ReadWriteMany" in store["spec"]["accessModes"], "vabs-store is not ReadWriteMany")

    # One image everywhere, and the one README and kustomization name.
    pods = {"coordinator": pod_spec(coord), "worker": pod_spec(job)}
    containers = {k: v["containers"][0] for k, v in pods.items()}
    images = {c["image"] for c in containers.values()}
    check(len(images) == 1, f"containers use different images: {sorted(images)}")
    image = images.pop()
    kust = yaml.safe_load(open(os.path.join(a.k8s_dir, "kustomization.yaml")))
    image_name, _, image_tag = image.partition(":")
    check(any(i["name"] == image_name and i.get("newTag") == image_tag for i in kust["images"]),
          f"kustomization.yaml images do not name {image}")
    listed = set(kust["resources"])
    for f, d in docs:
        if f != "kustomization.yaml" and d["kind"] != "Secret":
            check(f in listed, f"kustomization.yaml does not list {f}")
        if d["kind"] == "Secret":
            check(f not in listed, f"kustomization.yaml must not apply the Secret template {f}")
    readme = open(os.path.join(a.k8s_dir, "README.md")).read()
    check(f"-t {image}" in readme, f"README.md does not build the image {image}")

    # Resource requests on every container.
    for name, c in containers.items():
        req = c.get("resources", {}).get("requests", {})
        check("cpu" in req and "memory" in req, f"{name} container lacks cpu/memory requests")

    # Every mount names a pod volume; every claim has a PVC manifest; the store is shared.
    for name, pod in pods.items():
        volumes = {v["name"]: v for v in pod.get("volumes", [])}
        for m in containers[name].get("volumeMounts", []):
            check(m["name"] in volumes, f"{name}: volumeMount {m['name']} has no volume")
        for v in volumes.values():
            if "persistentVolumeClaim" in v:
                claim = v["persistentVolumeClaim"]["claimName"]
                check(get("PersistentVolumeClaim", claim) is not None, f"{name}: no PVC {claim}")
            if "secret" in v:
                check(v["secret"].get("defaultMode") == 0o400,
                      f"{name}: Secret volume {v['name']} should be defaultMode 0400")

    def store_mount(name):
        volumes = {v["name"]: v for v in pods[name]["volumes"]}
        for m in containers[name]["volumeMounts"]:
            v = volumes.get(m["name"], {})
            if v.get("persistentVolumeClaim", {}).get("claimName") == "vabs-store":
                return m["mountPath"]
        return None
    check(store_mount("coordinator") is not None, "coordinator does not mount vabs-store")
    check(store_mount("coordinator") == store_mount("worker"),
          "coordinator and workers mount vabs-store at different paths (ASSIGN's store_root "
          "is the coordinator's path)")

    # Arguments: subcommand, ports, Service, files from the ConfigMap and Secrets.
    cargs, wargs = containers["coordinator"]["args"], containers["worker"]["args"]
    check(cargs[0] == "coordinator" and wargs[0] == "worker", "args must start with the subcommand")
    cflags, wflags = flag_values(cargs), flag_values(wargs)
    check(cflags.get("--store") == store_mount("coordinator"), "--store is not the store mount")
    bind = re.fullmatch(r"tcp://0\.0\.0\.0:(\d+)", cflags.get("--bind", ""))
    ports = containers["coordinator"].get("ports", [])
    if check(bind is not None, "coordinator --bind must be tcp://0.0.0.0:PORT"):
        bind_port = int(bind.group(1))
        check(any(p["containerPort"] == bind_port for p in ports),
              f"coordinator containerPort does not match --bind port {bind_port}")
        sport = svc["spec"]["ports"][0]
        target = sport["targetPort"]
        named = {p.get("name"): p["containerPort"] for p in ports}
        check(named.get(target, target) == bind_port,
              f"Service targetPort {target} is not the coordinator port {bind_port}")
        connect = re.fullmatch(r"tcp://([a-z0-9.-]+):(\d+)", wflags.get("--connect", ""))
        if check(connect is not None, "worker --connect must be tcp://HOST:PORT"):
            check(connect.group(1) == svc["metadata"]["name"],
                  f"worker --connect host {connect.group(1)} is not the Service name")
            check(int(connect.group(2)) == sport["port"],
                  f"worker --connect port {connect.group(2)} is not the Service port")
    pod_labels = coord["spec"]["template"]["metadata"]["labels"]
    check(all(pod_labels.get(k) == v for k, v in svc["spec"]["selector"].items()),
          "Service selector does not match the coordinator pod labels")
    check(coord["spec"]["selector"]["matchLabels"].items() <= pod_labels.items(),
          "Deployment selector does not match its pod labels")
    threads = wflags.get("--threads", "")
    check(threads.isdigit() and
          str(containers["worker"]["resources"]["requests"]["cpu"]) == threads,
          f"worker --threads {threads} should equal its cpu request")
    for name, args in (("coordinator", cargs), ("worker", wargs)):
        volumes = {v["name"]: v for v in pods[name]["volumes"]}
        for arg in args:
            if arg.startswith("/etc/vabs/"):
                mounted_file(arg, containers[name], volumes, by_kind_name)

    # The ConfigMap's study is a valid StudySpec (protoc parses the text format).
    study = get("ConfigMap", "vabs-study")["data"]["study.textproto"]
    out = subprocess.run([a.protoc, "-I", a.source_dir, "--encode=vabs.proto.StudySpec",
                          os.path.join(a.source_dir, "shared/proto/study.proto")],
                         input=study.encode(), capture_output=True)
    check(out.returncode == 0,
          f"ConfigMap vabs-study: not a valid StudySpec: {out.stderr.decode().strip()}")

    # It is the committed smoke-test study, as its comment says.
    strip = lambda text: [l for l in text.splitlines() if l.strip() and not l.startswith("#")]
    with open(os.path.join(a.source_dir, "studies/slurm_test.textproto")) as f:
        check(strip(study) == strip(f.read()),
              "ConfigMap vabs-study differs from studies/slurm_test.textproto")

    # The flags the args use exist in the binary.
    for command, args in (("coordinator", cargs), ("worker", wargs)):
        known = help_flags(a.vabs, command)
        used = {x for x in args if x.startswith("--")}
        if known is None:
            continue  # help_flags recorded the failure
        for flag in sorted(used - known):
            check(False, f"vabs {command} --help does not list {flag}")
        # The cluster runs over CURVE: both sides name their keys.
        need = {"coordinator": {"--curve-secret", "--allow-list"},
                "worker": {"--curve-secret", "--server-key"}}[command]
        for flag in sorted(need - used):
            check(False, f"the {command} args lack {flag}: the cluster must run over CURVE")
    return report()


def report():
    for e in errors:
        print("FAIL:", e)
    if not errors:
        print("ok: deploy/k8s manifests agree with each other and with the binary")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
