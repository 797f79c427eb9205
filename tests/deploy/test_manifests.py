"""deploy/: the Kubernetes manifests validate against the API schemas (strict), and say what scale-out needs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

kubernetes_validate = pytest.importorskip("kubernetes_validate")

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _documents() -> list[dict[str, Any]]:
    kustomization = yaml.safe_load((DEPLOY / "k8s" / "kustomization.yaml").read_text())
    docs = []
    for name in kustomization["resources"]:
        docs += [d for d in yaml.safe_load_all((DEPLOY / "k8s" / name).read_text()) if d]
    return docs


def _kind(kind: str) -> dict[str, Any]:
    [doc] = [d for d in _documents() if d["kind"] == kind and "redis" not in d["metadata"]["name"]]
    return doc


def test_k8s_every_manifest_is_valid_strictly() -> None:
    docs = _documents()
    assert {d["kind"] for d in docs} >= {"Deployment", "Service", "PodDisruptionBudget", "HorizontalPodAutoscaler",
                                         "StatefulSet", "PersistentVolumeClaim"}
    for doc in docs:
        kubernetes_validate.validate(doc, kubernetes_validate.latest_version(), strict=True)


def test_k8s_kustomization_lists_every_file() -> None:
    listed = set(yaml.safe_load((DEPLOY / "k8s" / "kustomization.yaml").read_text())["resources"])
    assert listed == {p.name for p in (DEPLOY / "k8s").glob("*.yaml")} - {"kustomization.yaml"}


def test_k8s_deployment_probes_and_shared_state() -> None:
    deployment = _kind("Deployment")
    [container] = deployment["spec"]["template"]["spec"]["containers"]
    assert container["startupProbe"]["httpGet"]["path"] == "/health/ready"
    assert container["readinessProbe"]["httpGet"]["path"] == "/health/ready"
    assert container["livenessProbe"]["httpGet"]["path"] == "/health/live"  # a bad bundle is no crash loop
    env = {e["name"]: e.get("value") for e in container["env"]}
    assert env["GESTURE_JOBS_URL"].startswith("redis://gesture-redis:")
    claim = next(v for v in deployment["spec"]["template"]["spec"]["volumes"] if v["name"] == "data")
    volume = next(d for d in _documents() if d["kind"] == "PersistentVolumeClaim")
    assert claim["persistentVolumeClaim"]["claimName"] == volume["metadata"]["name"]
    assert "ReadWriteMany" in volume["spec"]["accessModes"]  # every replica reads every result
    assert deployment["spec"]["replicas"] >= 2
    assert deployment["spec"]["template"]["spec"]["terminationGracePeriodSeconds"] > 30  # the shutdown grace


def test_k8s_pdb_and_hpa_target_the_deployment() -> None:
    name = _kind("Deployment")["metadata"]["name"]
    assert _kind("HorizontalPodAutoscaler")["spec"]["scaleTargetRef"]["name"] == name
    labels = _kind("Deployment")["spec"]["selector"]["matchLabels"]
    assert _kind("PodDisruptionBudget")["spec"]["selector"]["matchLabels"] == labels


def test_compose_two_replicas_share_redis_and_a_volume() -> None:
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    service = compose["services"]["gesture"]
    assert service["deploy"]["replicas"] == 2 and "redis" in compose["services"]
    assert service["environment"]["GESTURE_JOBS_URL"] == "redis://redis:6379/0"
    mount = next(v for v in service["volumes"] if v.endswith(service["environment"]["GESTURE_DATA_DIR"]))
    assert mount.split(":")[0] in compose["volumes"]
    assert service["depends_on"]["redis"]["condition"] == "service_healthy"
