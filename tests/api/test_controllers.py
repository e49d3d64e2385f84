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


def test_openapi_lists_the_gain_names_and_the_server_refuses_any_other(client, anon, fake_registry):
    from console.teleop.controllers.tdpa import ALPHA_MAX

    models = anon.get("/openapi.json").json()["components"]["schemas"]
    names = {g.name for spec in fake_registry.values() for g in spec.gains_schema}
    declared = sorted(names | {ALPHA_MAX.name})
    for model in ("ConfigPatch", "ExperimentCreate"):
        prop = models[model]["properties"]["gains"]
        branch = next(b for b in prop.get("anyOf", [prop]) if b.get("type") == "object")
        assert branch["propertyNames"]["enum"] == declared
    assert "no_such_gain" not in declared
    before = client.get("/api/config").json()
    r = client.patch("/api/config", json={"gains": {"no_such_gain": 1.0}})
    assert r.status_code == 422 and "no_such_gain" in r.text
    assert client.get("/api/config").json() == before


def test_openapi_says_an_upload_gives_the_camera_one_way(anon):
    spec = anon.get("/openapi.json").json()
    form = spec["paths"]["/api/reconstructions"]["post"]["requestBody"]["content"]["multipart/form-data"]
    assert form["schema"]["anyOf"] == [{"required": ["fov_deg"]}, {"required": ["intrinsics"]}]
    assert "not both" in form["schema"]["properties"]["fov_deg"]["description"]


def test_openapi_bounds_a_master_target_and_ties_a_second_camera_to_the_first(anon):
    spec = anon.get("/openapi.json").json()
    target = spec["components"]["schemas"]["MasterTargetRequest"]["properties"]["position_m"]
    assert target["items"]["maximum"] == 0.35 and target["items"]["minimum"] == -0.35
    form = spec["paths"]["/api/reconstructions"]["post"]["requestBody"]["content"]["multipart/form-data"]
    assert form["schema"]["dependentRequired"] == {"intrinsics2": ["intrinsics", "motion"]}
    assert "between 1 and 179" in form["schema"]["properties"]["fov_deg"]["description"]
