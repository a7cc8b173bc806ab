"""Schema-level check of deploy/kubernetes/*.yaml (beyond yamllint): every document is a known
kind whose fields have the types the Kubernetes API expects, required fields are present, the
objects refer to each other consistently (selectors, ports, probe ports, names), and the
ConfigMap's config.json uses only settings the server binary knows.

usage: check_manifests.py DEPLOY_DIR SERVER_BINARY    (exit 0 = valid; messages name the problem)
"""

import glob
import json
import os
import re
import subprocess
import sys

import yaml

# A small structural schema: {field: type or nested schema}; "!" marks a required field;
# [schema] is a list of that schema.
META = {"!name": str, "labels": {"*": str}, "annotations": {"*": str}}
PROBE = {"grpc": {"!port": int, "service": str}, "exec": {"!command": [str]}, "periodSeconds": int,
         "timeoutSeconds": int, "failureThreshold": int, "initialDelaySeconds": int}
CONTAINER = {
    "!name": str, "!image": str, "imagePullPolicy": str, "args": [str], "command": [str],
    "ports": [{"name": str, "!containerPort": int, "protocol": str}],
    "env": [{"!name": str, "value": str,
             "valueFrom": {"secretKeyRef": {"!name": str, "!key": str}}}],
    "resources": {"requests": {"*": str}, "limits": {"*": str}},
    "securityContext": {"allowPrivilegeEscalation": bool, "readOnlyRootFilesystem": bool,
                        "capabilities": {"drop": [str], "add": [str]}, "runAsNonRoot": bool},
    "startupProbe": PROBE, "readinessProbe": PROBE, "livenessProbe": PROBE,
    "volumeMounts": [{"!name": str, "!mountPath": str, "subPath": str, "readOnly": bool}],
}
VOLUME = {"!name": str, "configMap": {"!name": str}, "secret": {"!secretName": str},
          "persistentVolumeClaim": {"!claimName": str, "readOnly": bool},
          "emptyDir": {"sizeLimit": str, "medium": str}}
POD_TEMPLATE = {"!metadata": {"labels": {"*": str}, "annotations": {"*": str}}, "!spec": {
    "terminationGracePeriodSeconds": int,
    "securityContext": {"runAsNonRoot": bool, "runAsUser": int, "runAsGroup": int, "fsGroup": int},
    "!containers": [CONTAINER], "volumes": [VOLUME]}}
PVC_SPEC = {"!accessModes": [str], "storageClassName": str,
            "!resources": {"!requests": {"!storage": str}}}
SCHEMAS = {
    ("v1", "ConfigMap"): {"!metadata": META, "!data": {"*": str}},
    ("v1", "Secret"): {"!metadata": META, "type": str, "stringData": {"*": str}, "data": {"*": str}},
    ("v1", "Service"): {"!metadata": META, "!spec": {
        "!selector": {"*": str}, "type": str,
        "!ports": [{"!name": str, "!port": int, "targetPort": (int, str), "protocol": str,
                    "appProtocol": str}]}},
    ("v1", "PersistentVolumeClaim"): {"!metadata": META, "!spec": PVC_SPEC},
    ("apps/v1", "StatefulSet"): {"!metadata": META, "!spec": {
        "!serviceName": str, "replicas": int, "!selector": {"!matchLabels": {"*": str}},
        "!template": POD_TEMPLATE,
        "volumeClaimTemplates": [{"!metadata": META, "!spec": PVC_SPEC}]}},
    ("apps/v1", "Deployment"): {"!metadata": META, "!spec": {
        "replicas": int, "!selector": {"!matchLabels": {"*": str}},
        "strategy": {"type": str, "rollingUpdate": {"maxUnavailable": (int, str), "maxSurge": (int, str)}},
        "!template": POD_TEMPLATE}},
    ("autoscaling/v2", "HorizontalPodAutoscaler"): {"!metadata": META, "!spec": {
        "!scaleTargetRef": {"!apiVersion": str, "!kind": str, "!name": str},
        "minReplicas": int, "!maxReplicas": int,
        "metrics": [{"!type": str,
                     "pods": {"!metric": {"!name": str, "selector": {"matchLabels": {"*": str}}},
                              "!target": {"!type": str, "averageValue": (str, int)}},
                     "external": {"!metric": {"!name": str, "selector": {"matchLabels": {"*": str}}},
                                  "!target": {"!type": str, "averageValue": (str, int),
                                              "value": (str, int)}},
                     "resource": {"!name": str, "!target": {"!type": str, "averageUtilization": int}}}],
        "behavior": {"scaleDown": {"stabilizationWindowSeconds": int},
                     "scaleUp": {"stabilizationWindowSeconds": int}}}},
    ("policy/v1", "PodDisruptionBudget"): {"!metadata": META, "!spec": {
        "minAvailable": (int, str), "maxUnavailable": (int, str),
        "!selector": {"!matchLabels": {"*": str}}}},
}

errors = []


def check(value, schema, where):
    if isinstance(schema, list):
        if not isinstance(value, list):
            errors.append(f"{where}: expected a list")
            return
        for i, item in enumerate(value):
            check(item, schema[0], f"{where}[{i}]")
    elif isinstance(schema, dict):
        if not isinstance(value, dict):
            errors.append(f"{where}: expected a mapping")
            return
        fields = {k.lstrip("!"): v for k, v in schema.items()}
        for key in schema:
            if key.startswith("!") and key[1:] not in value:
                errors.append(f"{where}: missing required field '{key[1:]}'")
        for key, item in value.items():
            if key in fields:
                check(item, fields[key], f"{where}.{key}")
            elif "*" in schema:
                check(item, schema["*"], f"{where}.{key}")
            else:
                errors.append(f"{where}: unknown field '{key}'")
    else:
        types = schema if isinstance(schema, tuple) else (schema,)
        if not isinstance(value, types) or (bool not in types and isinstance(value, bool)):
            errors.append(f"{where}: expected {'/'.join(t.__name__ for t in types)}, got {value!r}")


def main(deploy_dir, server_binary):
    docs = {}  # kind -> the server's object of that kind (named "articulate3d", else the first)
    every = []
    for path in sorted(glob.glob(os.path.join(deploy_dir, "*.yaml"))):
        for doc in yaml.safe_load_all(open(path)):
            where = os.path.basename(path)
            key = (doc.get("apiVersion"), doc.get("kind"))
            if key not in SCHEMAS:
                errors.append(f"{where}: unknown apiVersion/kind {key}")
                continue
            body = {k: v for k, v in doc.items() if k not in ("apiVersion", "kind")}
            check(body, SCHEMAS[key], f"{where}:{key[1]}")
            every.append(doc)
            if key[1] not in docs or doc.get("metadata", {}).get("name") == "articulate3d":
                docs[key[1]] = doc
    for kind in ("Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget", "ConfigMap"):
        if kind not in docs:
            errors.append(f"no {kind} in {deploy_dir}")
    if errors:
        return
    dep = docs["Deployment"]
    pod_labels = dep["spec"]["template"]["metadata"]["labels"]
    if dep["spec"]["selector"]["matchLabels"].items() - pod_labels.items():
        errors.append("Deployment selector does not match its pod labels")
    for kind in ("Service",):
        if docs[kind]["spec"]["selector"].items() - pod_labels.items():
            errors.append(f"{kind} selector matches no pod of the Deployment")
    if docs["PodDisruptionBudget"]["spec"]["selector"]["matchLabels"].items() - pod_labels.items():
        errors.append("PodDisruptionBudget selector matches no pod of the Deployment")
    if docs["HorizontalPodAutoscaler"]["spec"]["scaleTargetRef"]["name"] != dep["metadata"]["name"]:
        errors.append("HPA scaleTargetRef does not name the Deployment")
    spec = dep["spec"]["template"]["spec"]
    container = spec["containers"][0]
    ports = {p["containerPort"] for p in container.get("ports", [])}
    names = {p.get("name") for p in container.get("ports", [])}
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        if probe not in container:
            errors.append(f"the container has no {probe}")
        elif container[probe]["grpc"]["port"] not in ports:
            errors.append(f"{probe} port is not a container port")
    for port in docs["Service"]["spec"]["ports"]:
        if port.get("targetPort") not in names | ports:
            errors.append(f"Service port {port['name']} targets no container port")
    volumes = {v["name"] for v in spec.get("volumes", [])}
    for mount in container.get("volumeMounts", []):
        if mount["name"] not in volumes:
            errors.append(f"volumeMount {mount['name']} has no volume")
    if not spec.get("securityContext", {}).get("runAsNonRoot"):
        errors.append("the pod must run as non-root")
    config = json.loads(docs["ConfigMap"]["data"]["config.json"])
    help_text = subprocess.run([server_binary, "--help"], capture_output=True, text=True).stdout
    known = set(re.findall(r"--([a-z0-9-]+)", help_text))
    for key in config:
        if key.replace("_", "-") not in known:
            errors.append(f"ConfigMap config.json: '{key}' is not a server setting")
    listen_port = int(config["listen"].rsplit(":", 1)[1])
    if listen_port not in ports:
        errors.append(f"config listen port {listen_port} is not a container port")
    if config.get("drain_grace_s", 30) >= spec.get("terminationGracePeriodSeconds", 30):
        errors.append("terminationGracePeriodSeconds must exceed drain_grace_s")
    # A shared job store: the password file is on a mounted volume, and a StatefulSet in the
    # directory (the database) has a Service of its name that selects its pods.
    password_file = config.get("job_store_password_file")
    if password_file:
        mounts = [m["mountPath"].rstrip("/") + "/" for m in container.get("volumeMounts", [])]
        if not any(password_file.startswith(m) for m in mounts):
            errors.append(f"job_store_password_file {password_file} is on no volumeMount of the Deployment")
    services = {d["metadata"]["name"]: d for d in every if d["kind"] == "Service"}
    for sts in (d for d in every if d["kind"] == "StatefulSet"):
        service = services.get(sts["spec"]["serviceName"])
        labels = sts["spec"]["template"]["metadata"]["labels"]
        if not service:
            errors.append(f"StatefulSet {sts['metadata']['name']}: no Service {sts['spec']['serviceName']}")
        elif service["spec"]["selector"].items() - labels.items():
            errors.append(f"Service {service['metadata']['name']} selects no pod of its StatefulSet")
        elif config.get("job_store") and f"//{sts['spec']['serviceName']}:" not in config["job_store"]:
            errors.append(f"job_store does not name the database Service {sts['spec']['serviceName']}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
    for e in errors:
        print("check_manifests:", e, file=sys.stderr)
    print(f"check_manifests: {'FAILED' if errors else 'ok'} ({len(errors)} problems)")
    sys.exit(1 if errors else 0)
