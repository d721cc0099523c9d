"""API keys in TestClient: 401 without one, both headers accepted, each key sees its own jobs."""

from __future__ import annotations

from typing import Any

import pytest

from manhattan_mesh.service.settings import Settings, hash_key
from tests.service.conftest import KEY_A, KEY_B, KEY_UNKNOWN, Api, Upload, assert_problem


@pytest.fixture(scope="module")
def a_job(keyed_api: Api, small_cloud_upload: Upload) -> dict[str, Any]:
    """A finished job of key A."""
    response = keyed_api.submit(small_cloud_upload, headers={"Prefer": "wait=30"})
    assert response.status_code == 201, response.text
    assert response.json()["status"] == "succeeded", response.json()["error"]
    return response.json()


PROTECTED = [
    ("GET", "/v1/formats"), ("GET", "/v1/cameras"), ("GET", "/v1/reconstructions"),
    ("POST", "/v1/reconstructions"), ("GET", "/v1/reconstructions/abc"),
    ("DELETE", "/v1/reconstructions/abc"), ("GET", "/v1/reconstructions/abc/exports/glb"),
]


@pytest.mark.parametrize(("method", "path"), PROTECTED)
def test_no_key_is_401(keyed_api: Api, method: str, path: str) -> None:
    response = keyed_api.client.request(method, path)
    assert_problem(response, 401, "unauthorized", "API key is required",
                   "Authorization: Bearer", "X-API-Key")
    assert response.headers["WWW-Authenticate"].startswith("Bearer")


@pytest.mark.parametrize("headers", [
    {"Authorization": f"Bearer {KEY_UNKNOWN}"}, {"X-API-Key": KEY_UNKNOWN},
    {"Authorization": f"Bearer {KEY_A}x"}, {"X-API-Key": KEY_A.upper()},
    # A hash of a key is not the key.
    {"X-API-Key": hash_key(KEY_A)},
], ids=["bearer", "x-api-key", "suffix", "case", "hash"])
def test_wrong_key_is_401(keyed_api: Api, headers: dict[str, str]) -> None:
    response = keyed_api.client.get("/v1/reconstructions", headers=headers)
    assert_problem(response, 401, "unauthorized", "not valid")


def test_non_bearer_authorization_is_no_key(keyed_api: Api) -> None:
    response = keyed_api.client.get("/v1/formats", headers={"Authorization": f"Basic {KEY_A}"})
    assert_problem(response, 401, "unauthorized", "required")


@pytest.mark.parametrize("headers", [
    {"Authorization": f"Bearer {KEY_A}"}, {"Authorization": f"bearer  {KEY_A} "},
    {"X-API-Key": KEY_A}, {"X-API-Key": KEY_B},
], ids=["bearer", "bearer-lower", "x-api-key-a", "x-api-key-b"])
def test_either_header_is_accepted(keyed_api: Api, headers: dict[str, str]) -> None:
    response = keyed_api.client.get("/v1/formats", headers=headers)
    assert response.status_code == 200, response.text


@pytest.mark.parametrize("path", ["/healthz", "/readyz", "/metrics"])
def test_operations_need_no_key(keyed_api: Api, path: str) -> None:
    assert keyed_api.client.get(path).status_code == 200


def test_keys_are_held_hashed() -> None:
    settings = Settings(api_keys=f"{KEY_A}, sha256:{hash_key(KEY_B).upper()}")
    assert settings.api_keys == [hash_key(KEY_A), hash_key(KEY_B)]
    assert KEY_A not in repr(settings) and KEY_B not in repr(settings)


def test_each_key_sees_only_its_own_jobs(keyed_api: Api, a_job: dict[str, Any]) -> None:
    a, b = keyed_api, keyed_api.as_key(KEY_B)
    job = f"/v1/reconstructions/{a_job['id']}"
    assert a.get(job).status_code == 200
    assert a.get(f"{job}/exports/glb").status_code == 200
    for response in (b.get(job), b.get(f"{job}/exports/glb"), b.get(f"{job}/exports/json"),
                     b.delete(job)):
        assert_problem(response, 404, "job_not_found", a_job["id"])
    listed_a = a.get("/v1/reconstructions").json()
    listed_b = b.get("/v1/reconstructions").json()
    assert a_job["id"] in {item["id"] for item in listed_a["items"]}
    assert a_job["id"] not in {item["id"] for item in listed_b["items"]}
    assert listed_b["total"] == len(listed_b["items"])
    # B's failed delete left A's job alone.
    assert a.get(job).json()["status"] == "succeeded"


def test_the_same_idempotency_key_for_two_keys_is_two_jobs(keyed_api: Api,
                                                           ball_upload: Upload) -> None:
    a, b = keyed_api, keyed_api.as_key(KEY_B)
    headers = {"Idempotency-Key": "shared-key"}
    first = a.submit(ball_upload, headers=headers)
    other = b.submit(ball_upload, headers=headers)
    assert first.status_code == other.status_code == 202
    assert first.json()["id"] != other.json()["id"]
    assert a.submit(ball_upload, headers=headers).json()["id"] == first.json()["id"]
    a.wait(first.json()["id"])
    b.wait(other.json()["id"])


def test_delete_by_owner(keyed_api: Api, small_cloud_upload: Upload) -> None:
    a, b = keyed_api, keyed_api.as_key(KEY_B)
    job = a.submit(small_cloud_upload, headers={"Prefer": "wait=30"}).json()
    url = f"/v1/reconstructions/{job['id']}"
    assert a.get(f"{url}/exports/obj").status_code == 200
    folder = keyed_api.settings.data_dir / "jobs" / job["id"]
    assert any((folder / "exports").iterdir())
    assert_problem(b.delete(url), 404, "job_not_found")
    assert folder.is_dir()
    assert a.delete(url).status_code == 204
    assert not folder.exists()
    assert_problem(a.get(url), 404, "job_not_found")


def test_without_keys_everyone_is_anonymous(api: Api, cloud_job: dict[str, Any]) -> None:
    # A key sent to a service without keys is ignored, not refused.
    for headers in ({}, {"X-API-Key": KEY_A}, {"Authorization": f"Bearer {KEY_B}"}):
        response = api.client.get(f"/v1/reconstructions/{cloud_job['id']}", headers=headers)
        assert response.status_code == 200
        listed = api.client.get("/v1/reconstructions?limit=1000", headers=headers).json()
        assert cloud_job["id"] in {item["id"] for item in listed["items"]}
