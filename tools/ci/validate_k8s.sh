#!/usr/bin/env bash
# Validates every Kubernetes manifest in deploy/k8s/ against a Kubernetes version's schemas
# with kubernetes-validate (PyPI), strictly (unknown fields are errors). Exits non-zero on
# any error, or if there is nothing to validate.
#
#   pip install kubernetes-validate
#   tools/ci/validate_k8s.sh              # default K8S_VERSION
#   K8S_VERSION=1.33.0 tools/ci/validate_k8s.sh
set -euo pipefail

K8S_VERSION="${K8S_VERSION:-1.31.0}"
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
dir="$root/deploy/k8s"

if ! command -v kubernetes-validate >/dev/null 2>&1; then
    echo "validate_k8s: kubernetes-validate is not installed (pip install kubernetes-validate)" >&2
    exit 2
fi

shopt -s nullglob
files=("$dir"/*.yaml "$dir"/*.yml)
if [ "${#files[@]}" -eq 0 ]; then
    echo "validate_k8s: no manifests in $dir" >&2
    exit 1
fi

# Every document must also say what it is: an empty or kind-less document would be skipped
# silently by some tools.
status=0
for f in "${files[@]}"; do
    if ! grep -qE '^kind: [A-Za-z]+' "$f"; then
        echo "validate_k8s: $f has no 'kind:'" >&2
        status=1
    fi
done

echo "validate_k8s: ${#files[@]} file(s) against Kubernetes $K8S_VERSION (strict)"
if ! kubernetes-validate --strict --kubernetes-version "$K8S_VERSION" "${files[@]}"; then
    status=1
fi
if [ "$status" -ne 0 ]; then
    echo "validate_k8s: FAILED" >&2
else
    echo "validate_k8s: all manifests valid"
fi
exit "$status"
