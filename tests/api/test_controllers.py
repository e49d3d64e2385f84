"""``GET /api/controllers``: each controller with its gains schema."""

import api_fake_world


def test_every_controller_is_listed_with_its_gains(client, fake_registry):
    r = client.get("/api/controllers")
    assert r.status_code == 200
    body = r.json()
    assert body["count"] == len(fake_registry) == len(body["data"])
    assert body["default"] == "kff_rsc"
    by_name = {c["name"]: c for c in body["data"]}
    assert set(by_name) == set(fake_registry)
    kp = next(g for g in by_name["kff_rsc"]["gains"] if g["name"] == "kp")
    assert kp == {
        "name": "kp",
        "unit": "N/m",
        "min": 0.0,
        "max": 5000.0,
        "default": 500.0,
        "help": "position gain",
    }
    assert by_name["wave"]["description"] == "Wave variables."


def test_openapi_lists_the_valid_names(anon, fake_registry):
    models = anon.get("/openapi.json").json()["components"]["schemas"]
    enum = next(b["enum"] for b in models["ConfigPatch"]["properties"]["controller"]["anyOf"] if "enum" in b)
    assert enum == sorted(fake_registry)
    assert models["ExperimentCreate"]["properties"]["task"]["enum"] == list(api_fake_world.TASKS)
