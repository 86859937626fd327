#!/usr/bin/env python3
"""Cross-checks deploy/'s Kubernetes manifests and compose file against each other and the
binary, where a schema check cannot look (k8s-validate.sh runs the schema check):

- kustomization.yaml lists every file in k8s/, and every file it names exists;
- every ConfigMap, Secret and PersistentVolumeClaim a pod mounts is generated or declared,
  and every subPath / secret key it mounts is a file of that generator;
- every Service selects a pod template, and its named target ports are ports of that pod;
- every service address in the environment (CAPTURE_REPLAY, CAPTURE_PARAMETERS) names a
  Service and one of its ports;
- every file path in the environment (configs, token files) lies under a mount;
- every CAPTURE_* variable set, in the manifests and in compose.yaml, is one that the
  container's `capture <role>` reads (from its `--help`).

    deploy/ci/check-manifests.py BINARY      # BINARY: a built `capture`
"""

import pathlib
import subprocess
import sys

import yaml

DEPLOY = pathlib.Path(__file__).resolve().parent.parent
failures = []


def fail(message):
    failures.append(message)


def load_all(path):
    return [doc for doc in yaml.safe_load_all(path.read_text()) if doc]


def env_of(container):
    return {item["name"]: item.get("value", "") for item in container.get("env", [])}


help_cache = {}


def env_names_read_by(binary, role):
    """The variables `capture ROLE --help` lists as `[env: NAME=]`."""
    if role not in help_cache:
        text = subprocess.run(
            [binary, role, "--help"], capture_output=True, text=True, check=True
        ).stdout
        help_cache[role] = {
            part.split("=")[0].split("]")[0]
            for part in text.split("[env: ")[1:]
        }
    return help_cache[role]


def check_env_names(binary, where, role, names):
    known = env_names_read_by(binary, role)
    for name in names:
        if name.startswith("CAPTURE_") and name not in known:
            fail(f"{where}: `capture {role}` does not read {name}")


def check_kubernetes(binary):
    kustomization = yaml.safe_load((DEPLOY / "kustomization.yaml").read_text())
    listed = {DEPLOY / name for name in kustomization["resources"]}
    present = set((DEPLOY / "k8s").glob("*.yaml"))
    for path in sorted(present - listed):
        fail(f"kustomization.yaml does not list {path.relative_to(DEPLOY)}")
    for path in sorted(listed - present):
        fail(f"kustomization.yaml lists {path.relative_to(DEPLOY)}, which does not exist")

    def generated(kind):
        names = {}
        for generator in kustomization.get(kind, []):
            keys = set()
            for entry in generator["files"]:
                key, _, source = entry.rpartition("=")
                source = source or entry
                if not (DEPLOY / source).is_file():
                    fail(f"kustomization.yaml {kind} {generator['name']}: no file {source}")
                keys.add(key or pathlib.Path(source).name)
            names[generator["name"]] = keys
        return names

    config_maps = generated("configMapGenerator")
    secrets = generated("secretGenerator")
    resources = [doc for path in sorted(listed & present) for doc in load_all(path)]
    claims = {doc["metadata"]["name"] for doc in resources if doc["kind"] == "PersistentVolumeClaim"}
    services = {doc["metadata"]["name"]: doc for doc in resources if doc["kind"] == "Service"}
    workloads = [doc for doc in resources if doc["kind"] in ("Deployment", "StatefulSet")]

    for workload in workloads:
        where = f"{workload['kind']}/{workload['metadata']['name']}"
        spec = workload["spec"]
        pod = spec["template"]["spec"]
        template_labels = spec["template"]["metadata"]["labels"]
        for key, value in spec["selector"]["matchLabels"].items():
            if template_labels.get(key) != value:
                fail(f"{where}: selector {key}={value} does not match its pod template")
        templates = {t["metadata"]["name"] for t in spec.get("volumeClaimTemplates", [])}
        volumes = {}
        for volume in pod.get("volumes", []):
            if "configMap" in volume:
                name = volume["configMap"]["name"]
                if name not in config_maps:
                    fail(f"{where}: volume {volume['name']} mounts unknown ConfigMap {name}")
                volumes[volume["name"]] = config_maps.get(name, set())
            elif "secret" in volume:
                name = volume["secret"]["secretName"]
                if name not in secrets:
                    fail(f"{where}: volume {volume['name']} mounts unknown Secret {name}")
                volumes[volume["name"]] = secrets.get(name, set())
            elif "persistentVolumeClaim" in volume:
                name = volume["persistentVolumeClaim"]["claimName"]
                if name not in claims:
                    fail(f"{where}: volume {volume['name']} claims unknown PVC {name}")
                volumes[volume["name"]] = None
        for template in templates:
            volumes[template] = None
        for container in pod["containers"]:
            mounts = []
            for mount in container.get("volumeMounts", []):
                if mount["name"] not in volumes:
                    fail(f"{where}: mount of undeclared volume {mount['name']}")
                    continue
                keys = volumes[mount["name"]]
                if "subPath" in mount and keys is not None and mount["subPath"] not in keys:
                    fail(f"{where}: subPath {mount['subPath']} is not a key of {mount['name']}")
                mounts.append((mount["mountPath"], mount.get("subPath"), keys))
            env = env_of(container)
            check_env_names(binary, where, container["args"][0], env)
            for name, value in env.items():
                if name.endswith(("_CONFIG", "_FILE")):
                    covered = any(
                        value == path
                        or (sub is None and keys is not None and value.startswith(path + "/")
                            and value[len(path) + 1:] in keys)
                        for path, sub, keys in mounts
                    )
                    if not covered:
                        fail(f"{where}: {name}={value} is not a mounted file")
                if name in ("CAPTURE_REPLAY", "CAPTURE_PARAMETERS"):
                    host, _, port = value.rpartition(":")
                    service = services.get(host)
                    if service is None:
                        fail(f"{where}: {name}={value} names no Service")
                    elif int(port) not in [p["port"] for p in service["spec"]["ports"]]:
                        fail(f"{where}: {name}={value}: Service {host} has no port {port}")

    for name, service in services.items():
        selector = service["spec"]["selector"]
        selected = [
            w for w in workloads
            if all(w["spec"]["template"]["metadata"]["labels"].get(k) == v for k, v in selector.items())
        ]
        if not selected:
            fail(f"Service/{name} selects no pod template")
        ports = {
            p["name"]
            for w in selected
            for c in w["spec"]["template"]["spec"]["containers"]
            for p in c.get("ports", [])
        }
        for port in service["spec"]["ports"]:
            target = port.get("targetPort")
            if isinstance(target, str) and target not in ports:
                fail(f"Service/{name}: target port {target} is no port of the pods it selects")
    return len(resources)


def check_compose(binary):
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    for name, service in compose["services"].items():
        role = service["command"][0]
        check_env_names(binary, f"compose service {name}", role, service.get("environment", {}))
        mounted = {c["target"] for c in service.get("configs", [])}
        mounted |= {f"/run/secrets/{s}" for s in service.get("secrets", [])}
        for variable, value in service.get("environment", {}).items():
            if variable.endswith(("_CONFIG", "_FILE")) and value not in mounted:
                fail(f"compose service {name}: {variable}={value} is not a mounted config or secret")
    return len(compose["services"])


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    binary = sys.argv[1]
    resources = check_kubernetes(binary)
    services = check_compose(binary)
    for message in failures:
        print(f"check-manifests: {message}", file=sys.stderr)
    if failures:
        sys.exit(1)
    print(f"check-manifests: {resources} Kubernetes resources and {services} compose services agree")


if __name__ == "__main__":
    main()
