# Kubernetes: `kubectl apply -k deploy/` deploys the manifests in k8s/ into the namespace
# `capture`, with the same TOML configs as compose (config/), the replay token from
# secrets/replay_token and the parameters service's token from secrets/parameters_token
# (replace both first). Scale actors: `kubectl -n capture scale
# deployment/actor --replicas=8`.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: capture
resources:
  - k8s/namespace.yaml
  - k8s/replay.yaml
  - k8s/learner.yaml
  - k8s/actor.yaml
  - k8s/evaluator.yaml
configMapGenerator:
  - name: capture-config
    files:
      - config/replay.toml
      - config/learner.toml
      - config/actor.toml
secretGenerator:
  - name: capture-replay-token
    files:
      - replay_token=secrets/replay_token
  - name: capture-parameters-token
    files:
      - parameters_token=secrets/parameters_token
# Where the image lives in your registry: `kustomize edit set image capture=REGISTRY/capture:TAG`.
images:
  - name: capture
    newName: capture
    newTag: latest
