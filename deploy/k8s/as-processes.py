#!/usr/bin/env python3
"""Runs the containers of deploy/k8s/*.yaml as processes on this host, with the commands the
manifests give them, and checks that they make a working run: the demo store comes up
healthy, the learner fetches its demonstration and checkpoints to the store with the Secret's
token, the actor replicas join over gRPC with it, all of it over mutual TLS, and the learner
reports a mean return of at least the threshold through `pofd policy info`; a client without
a certificate is refused.

What a cluster would provide is mapped onto the host: each Service name and each container's
0.0.0.0 listen address become 127.0.0.1 on a free port, ConfigMap and Secret mounts become
files, volumes become directories, a TLS Secret's placeholders become a certificate from
`pofd certs` (as cert-manager or `kubectl create secret` would provide one), and
`--actor-id auto` (a seed from the pod's host name, which all processes here share) becomes a
distinct number per replica.

Usage: as-processes.py POFD_BINARY MANIFEST_DIR [MIN_RETURN]
"""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time

import yaml


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def load(manifest_dir):
    docs = []
    for name in sorted(os.listdir(manifest_dir)):
        if name.endswith(".yaml"):
            with open(os.path.join(manifest_dir, name)) as f:
                docs += [d for d in yaml.safe_load_all(f) if d]
    return docs


def main():
    pofd, manifest_dir = sys.argv[1], sys.argv[2]
    min_return = float(sys.argv[3]) if len(sys.argv) > 3 else 400.0
    docs = load(manifest_dir)
    by_kind = {}
    for d in docs:
        by_kind.setdefault(d["kind"], {})[d["metadata"]["name"]] = d
    config = dict(by_kind["ConfigMap"]["pofd-config"]["data"])
    # A run id of its own, so that this never meets another run's shared memory or checkpoints.
    config["run"] = f"k8s-local-{os.getpid()}"
    # The preset's 150k steps reach the target from the deterministic policy, but the check
    # here reads the learner's recent (sampled) training returns, which reached 475 in most
    # runs, peaked at 458 in one, and took 1077 iterations (276k steps) in another: a longer
    # budget, as the compose test gives its learner, and the compose test's bar of 400 (an
    # untrained policy's returns are about 20).
    # Before the ConfigMap's own lines, so that it stays a top-level key whatever they hold.
    config["config.toml"] = "steps = 500_000\n" + config["config.toml"]
    secrets = {n: s.get("stringData", {}) for n, s in by_kind["Secret"].items()}
    work = tempfile.mkdtemp(prefix="pofd-k8s-")
    tls = os.path.join(work, "tls")
    for name, secret in by_kind["Secret"].items():
        if secret.get("type") == "kubernetes.io/tls":
            hosts = [a for svc in by_kind["Service"] for a in ("--host", svc)]
            subprocess.run([pofd, "certs", "--out", tls] + hosts, check=True,
                           capture_output=True)
            secrets[name] = {}
            for key in ("ca.crt", "tls.crt", "tls.key"):
                with open(os.path.join(tls, key)) as f:
                    secrets[name][key] = f.read()

    # Services: name:port -> 127.0.0.1:free, and which pods (by label) listen behind them.
    address = {}
    listen = {}
    for name, svc in by_kind["Service"].items():
        for p in svc["spec"]["ports"]:
            local = f"127.0.0.1:{free_port()}"
            address[f"{name}:{p['port']}"] = local
            listen[(svc["spec"]["selector"]["app.kubernetes.io/name"], p["port"])] = local

    children = []

    def volume_dirs(pod, workload):
        """mountPath -> a directory on this host with what the volume would hold."""
        volumes = {v["name"]: v for v in pod.get("volumes", [])}
        for t in workload["spec"].get("volumeClaimTemplates", []):
            volumes[t["metadata"]["name"]] = {"name": t["metadata"]["name"], "emptyDir": {}}
        mounts = {}
        for c in pod["containers"]:
            for m in c.get("volumeMounts", []):
                v = volumes[m["name"]]
                d = os.path.join(work, workload["metadata"]["name"], m["name"])
                os.makedirs(d, exist_ok=True)
                if "configMap" in v:
                    for item in v["configMap"]["items"]:
                        with open(os.path.join(d, item["path"]), "w") as f:
                            f.write(config[item["key"]])
                if "secret" in v:
                    for key, value in secrets[v["secret"]["secretName"]].items():
                        with open(os.path.join(d, key), "w") as f:
                            f.write(value)
                        # As the kubelet would mount it (Kubernetes' default is 0644).
                        os.chmod(os.path.join(d, key), v["secret"].get("defaultMode", 0o644))
                mounts[m["mountPath"]] = d
        return mounts

    def command(workload, replica):
        pod = workload["spec"]["template"]["spec"]
        app = workload["spec"]["template"]["metadata"]["labels"]["app.kubernetes.io/name"]
        mounts = volume_dirs(pod, workload)
        (container,) = pod["containers"]
        env = {}
        for e in container.get("env", []):
            ref = e["valueFrom"]["configMapKeyRef"]
            assert ref["name"] == "pofd-config", ref
            env[e["name"]] = config[ref["key"]]
        args = []
        for a in container["args"]:
            a = re.sub(r"\$\((\w+)\)", lambda m: env[m.group(1)], str(a))
            a = re.sub(r"0\.0\.0\.0:(\d+)", lambda m: listen[(app, int(m.group(1)))], a)
            for service, local in address.items():
                a = a.replace(service, local)
            for path in sorted(mounts, key=len, reverse=True):
                if a == path or a.startswith(path + "/"):
                    a = mounts[path] + a[len(path):]
                    break
            args.append(a)
        if "auto" in args and args[args.index("auto") - 1] == "--actor-id":
            args[args.index("auto")] = str(replica + 1)
        return [pofd] + args

    def start(kind, name, replica=0):
        argv = command(by_kind[kind][name], replica)
        log = open(os.path.join(work, f"{name}-{replica}.log"), "w")
        print("k8s-local: " + " ".join(argv[1:]), flush=True)
        children.append((f"{name}-{replica}", subprocess.Popen(argv, stdout=log, stderr=log)))

    def healthy(url, seconds):
        deadline = time.time() + seconds
        while time.time() < deadline:
            if subprocess.run([pofd, "health", url, "--tls", tls],
                              capture_output=True).returncode == 0:
                return
            for name, p in children:
                if p.poll() is not None:
                    fail(f"{name} exited with {p.returncode}")
            time.sleep(0.3)
        fail(f"{url} was not healthy within {seconds} s")

    def fail(why):
        print(f"k8s-local: FAILED: {why}", flush=True)
        for name, _ in children:
            with open(os.path.join(work, f"{name}.log")) as f:
                print(f"--- {name} (last lines)\n" + "".join(f.readlines()[-15:]), flush=True)
        raise SystemExit(1)

    try:
        store = "https://" + address["pofd-demo-store:50051"]
        learner = "https://" + address["pofd-learner:50052"]
        start("StatefulSet", "pofd-demo-store")
        healthy(store, 30)
        start("Deployment", "pofd-learner")
        healthy(learner, 60)
        replicas = by_kind["Deployment"]["pofd-actor"]["spec"]["replicas"]
        for r in range(replicas):
            start("Deployment", "pofd-actor", r)
        deadline, info = time.time() + 300, {}
        while time.time() < deadline:
            out = subprocess.run([pofd, "policy", "--learner", learner, "--tls", tls,
                                  "--json", "info"], capture_output=True, text=True)
            if out.returncode == 0 and out.stdout.strip():
                info = json.loads(out.stdout)
                if info["mean_return"] is not None and info["mean_return"] >= min_return:
                    break
            for name, p in children:
                if p.poll() is not None and not name.startswith("pofd-learner"):
                    fail(f"{name} exited with {p.returncode}")
            time.sleep(1)
        else:
            fail(f"no mean return >= {min_return} within 300 s (last: {info})")
        listed = subprocess.run([pofd, "checkpoints", "--store", store, "--tls", tls,
                                 "--json", "ls", "--run", config["run"]],
                                capture_output=True, text=True)
        if listed.returncode != 0 or not json.loads(listed.stdout):
            fail(f"no checkpoint of run {config['run']} in the store: {listed.stderr}")
        # Mutual TLS: trusting the CA is not enough, a client must present a certificate.
        bare = os.path.join(tls, "ca")
        unsigned = subprocess.run([pofd, "checkpoints", "--store", store, "--tls", bare,
                                   "ls"], capture_output=True, text=True)
        if unsigned.returncode == 0:
            fail("the store answered a client without a certificate")
        print(f"k8s-local: {replicas} gRPC actors; the learner reports mean return "
              f"{info['mean_return']} at iteration {info['iteration']}; "
              f"{len(json.loads(listed.stdout))} checkpoints in the store", flush=True)
    finally:
        for _, p in reversed(children):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for _, p in children:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        subprocess.run(["rm", "-rf", work])


if __name__ == "__main__":
    main()
