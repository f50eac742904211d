#!/usr/bin/env bash
# CI check of deploy/k8s: a strict schema check of every manifest with kubernetes-validate
# (PyPI; it carries the Kubernetes JSON schemas, so nothing is fetched from GitHub), a check
# that the validator does refuse a broken manifest, then the manifests' own commands run as
# processes on this host (as-processes.py) until the learner reports the CartPole target.
# Installs kubernetes-validate into a virtual environment it reuses.
set -Eeuo pipefail
trap 'echo "test-k8s: line $LINENO exited $?: $BASH_COMMAND"' ERR
cd "$(dirname "$0")"
kubernetes_version=1.31.0
venv=${POFD_K8S_VENV:-$HOME/.cache/pofd-kubernetes-validate}
if ! "$venv/bin/kubernetes-validate" --version >/dev/null 2>&1; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q kubernetes-validate==1.37.0
fi
"$venv/bin/kubernetes-validate" --strict --quiet -k "$kubernetes_version" ./*.yaml
echo "test-k8s: every manifest passes the Kubernetes $kubernetes_version schemas (strict)"
broken=$(mktemp --suffix .yaml)
trap 'rm -f "$broken"' EXIT
sed 's/containerPort:/containerPrt:/' actor.yaml learner.yaml > "$broken"
if "$venv/bin/kubernetes-validate" --strict --quiet -k "$kubernetes_version" "$broken" >/dev/null 2>&1; then
  echo "test-k8s: the validator accepted a misspelt field"; exit 1
fi
target=${CARGO_TARGET_DIR:-../../target}
pofd=$(cd "$target/release" && pwd)/pofd
"$venv/bin/python" as-processes.py "$pofd" .
