#!/usr/bin/env bash
# Validates deploy/'s Kubernetes manifests without a cluster:
#   1. every resource in deploy/k8s/ against the Kubernetes 1.30 OpenAPI schemas, strictly
#      (unknown fields refused), with kubernetes-validate from PyPI (its schemas ship inside);
#   2. when kubectl is on the path, the same for what `kubectl kustomize deploy` renders
#      (generated ConfigMap and Secret included);
#   3. check-manifests.py: names, ports, mounts and variables agree with each other, with
#      compose.yaml and with the binary.
#
#   deploy/ci/k8s-validate.sh [BINARY]     # default target/debug/capture
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
binary=${1:-$repo/target/debug/capture}
KUBERNETES=1.30.0
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet --disable-pip-version-check kubernetes-validate==1.37.0
validate() { "$work/venv/bin/kubernetes-validate" --strict --quiet -k "$KUBERNETES" "$@"; }

validate "$repo"/deploy/k8s/*.yaml
echo "k8s validate: deploy/k8s/*.yaml match the Kubernetes $KUBERNETES schemas"
if command -v kubectl >/dev/null; then
  kubectl kustomize "$repo/deploy" >"$work/rendered.yaml"
  validate "$work/rendered.yaml"
  echo "k8s validate: kubectl kustomize deploy renders $(grep -c '^kind:' "$work/rendered.yaml") valid resources"
else
  echo "k8s validate: no kubectl here, so the kustomize rendering is not checked"
fi
"$work/venv/bin/python" "$repo/deploy/ci/check-manifests.py" "$binary"
