"""What the bridge tells a flight controller, field by field, against the physics.

Lockstep runs against ``vsqp-link fc``, with perfect and with noisy sensors; every
frame sent is in the log. Each field of ``HIL_SENSOR``, ``HIL_STATE_QUATERNION`` and
``HIL_GPS`` is checked against the log's ground truth and IMU channels through
computations of its own: scipy's rotations for the magnetometer, the ISA from its
constants for the barometer, the haversine distance for the geodetic position; with
noise, the errors' spread against the configured one.
"""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from helpers import isa_pressure_hpa
from hil_peer import fc_process, free_udp_port, read_frames
from scipy.spatial.transform import Rotation

from vsqp_link.cli import main
from vsqp_link.hil.protocol import mavlink
from vsqp_link.logs.reader import read_metadata, read_topic
from vsqp_link.logs.schemas import SCHEMAS
from vsqp_link.plant import ImuConfig
from vsqp_link.plant.sensors import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, MAG_NED_GAUSS

G0 = 9.80665
EARTH_RADIUS_M = 6_371_000.0  # the mean radius; the haversine check is independent of it


def assert_single_of(sent, logged) -> None:
    """``sent`` is ``logged`` in single precision: within half an ulp of float32, and
    the log's 10 significant digits."""
    np.testing.assert_allclose(sent, logged, rtol=2**-24 + 1e-9, atol=0)


def _haversine_m(lat1, lon1, lat2, lon2) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a))


def _fly(folder, noise: bool):
    log = folder / f"noise-{noise}.mcap"
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}"):
        args = ["hil", "--port", f"udpout:127.0.0.1:{port}", "-c", "andi", "-s", "roll-step"]
        # every value as float32 holds it, to hold the frames sent against
        args += ["--seed", "7", "--out", str(log), "--exact-log", "--json"]
        assert main([*args, "--noise"] if noise else args) == 0
    sent: dict[str, dict[int, object]] = {}
    parser = mavlink.MAVLink(None)
    for data in read_frames(log)["to_fc"]:
        for m in parser.parse_buffer(data) or []:
            if hasattr(m, "time_usec"):
                sent.setdefault(m.get_type(), {})[m.time_usec] = m
            elif m.get_type() in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):  # 2 ms apart
                sent.setdefault(m.get_type(), {})[m.time_boot_ms * 1000] = m
    by_time = {}
    for topic in ("/vsqp/truth", "/vsqp/imu", "/vsqp/navigation", "/vsqp/gps"):
        _, msgs = read_topic(log, topic)
        by_time[topic] = {
            m["timestamp"]["sec"] * 1_000_000 + m["timestamp"]["nsec"] // 1000: m for m in msgs
        }
    # the log says what was sent
    assert json.loads(read_metadata(log)["run"]["imu"])["navigation"] is True
    # the fixes sent, as Foxglove's Map panel reads them
    validate = jsonschema.Draft202012Validator(SCHEMAS["foxglove.LocationFix"]).validate
    assert sorted(by_time["/vsqp/gps"]) == sorted(sent["HIL_GPS"])
    for t, fix in by_time["/vsqp/gps"].items():
        validate(fix)
        m = sent["HIL_GPS"][t]
        assert fix["latitude"] == pytest.approx(m.lat * 1e-7, abs=1e-12)
        assert fix["longitude"] == pytest.approx(m.lon * 1e-7, abs=1e-12)
        assert fix["altitude"] == pytest.approx(m.alt * 1e-3, abs=1e-9)
        h, v = (m.eph / 100) ** 2, (m.epv / 100) ** 2
        assert fix["position_covariance"] == pytest.approx([h, 0, 0, 0, h, 0, 0, 0, v])
    return sent, by_time["/vsqp/truth"], by_time["/vsqp/imu"], by_time["/vsqp/navigation"]


@pytest.fixture(scope="module")
def exact_hil_log(tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("hilmsg"), noise=False)


@pytest.fixture(scope="module")
def noisy_hil_log(tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("hilmsg"), noise=True)


def test_hil_sensor_carries_the_imu_and_the_field_and_pressure_of_the_true_state(exact_hil_log):
    sent, truth, imu, _ = exact_hil_log
    sensors = sent["HIL_SENSOR"]
    assert len(sensors) == 1500  # 3 s at 500 Hz
    for t, m in list(sensors.items())[::50]:
        s, i = truth[t], imu[t]
        assert_single_of([m.xacc, m.yacc, m.zacc], i["accel_m_s2"])
        assert_single_of([m.xgyro, m.ygyro, m.zgyro], i["gyro_rad_s"])
        q = s["attitude"]
        body_to_ned = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]])
        mag = body_to_ned.inv().apply(MAG_NED_GAUSS)
        np.testing.assert_allclose([m.xmag, m.ymag, m.zmag], mag, rtol=0, atol=1e-6)
        h = HOME_ALT_M - s["position_ned_m"][2]
        assert m.abs_pressure == pytest.approx(isa_pressure_hpa(h), abs=2e-3)
        assert m.pressure_alt == pytest.approx(h, abs=1e-5)
        assert m.fields_updated & 0x1FFF == 0x1FFF


def test_hil_state_quaternion_is_the_ground_truth_not_the_noisy_imu(noisy_hil_log):
    sent, truth, imu, _ = noisy_hil_log
    states = sent["HIL_STATE_QUATERNION"]
    assert len(states) == 30  # 10 Hz over 3 s
    gyro_gap = []
    for t, m in states.items():
        s = truth[t]
        q = s["attitude"]
        assert_single_of(m.attitude_quaternion, [q["w"], q["x"], q["y"], q["z"]])
        rates = [m.rollspeed, m.pitchspeed, m.yawspeed]
        assert_single_of(rates, s["rates_rad_s"])
        gyro_gap.append(np.abs(np.array(rates) - imu[t]["gyro_rad_s"]).max())
        mg = np.array(s["specific_force_m_s2"]) / G0 * 1000
        assert np.abs(np.array([m.xacc, m.yacc, m.zacc]) - mg).max() <= 0.5
        v = np.array(s["velocity_ned_m_s"]) * 100
        assert np.abs(np.array([m.vx, m.vy, m.vz]) - v).max() <= 0.5
        assert m.true_airspeed == m.ind_airspeed == round(np.linalg.norm(v))  # no wind
        north, east, down = s["position_ned_m"]
        assert m.alt == round((HOME_ALT_M - down) * 1000)
        here = _haversine_m(HOME_LAT_DEG, HOME_LON_DEG, m.lat * 1e-7, m.lon * 1e-7)
        assert here == pytest.approx(math.hypot(north, east), abs=0.02)  # 1e-7 deg is 1 cm
    # the IMU's noise (0.002 rad/s) is not in the truth
    assert np.median(gyro_gap) > 5e-4


def test_the_state_messages_of_every_tick_are_the_true_state(noisy_hil_log):
    sent, truth, _, _ = noisy_hil_log
    attitudes, positions = sent["ATTITUDE_QUATERNION"], sent["LOCAL_POSITION_NED"]
    assert len(attitudes) == len(positions) == 1500
    for t, m in attitudes.items():
        s = truth[t]
        q = s["attitude"]
        assert_single_of([m.q1, m.q2, m.q3, m.q4], [q[k] for k in "wxyz"])
        assert_single_of([m.rollspeed, m.pitchspeed, m.yawspeed], s["rates_rad_s"])
        p = positions[t]
        assert_single_of([p.x, p.y, p.z], s["position_ned_m"])
        assert_single_of([p.vx, p.vy, p.vz], s["velocity_ned_m_s"])


def test_hil_gps_gives_the_true_position_and_velocity(exact_hil_log):
    sent, truth, _, _ = exact_hil_log
    fixes = sent["HIL_GPS"]
    assert len(fixes) == 30
    for t, m in fixes.items():
        s = truth[t]
        north, east, down = s["position_ned_m"]
        vn, ve, vd = s["velocity_ned_m_s"]
        assert m.fix_type == 3 and m.satellites_visible >= 6
        here = _haversine_m(HOME_LAT_DEG, HOME_LON_DEG, m.lat * 1e-7, m.lon * 1e-7)
        assert here == pytest.approx(math.hypot(north, east), abs=0.02)
        # north of home is a larger latitude, east a larger longitude
        assert (m.lat * 1e-7 - HOME_LAT_DEG) * north >= 0
        assert (m.lon * 1e-7 - HOME_LON_DEG) * east >= 0
        assert m.alt == round((HOME_ALT_M - down) * 1000)
        assert [m.vn, m.ve, m.vd] == [round(vn * 100), round(ve * 100), round(vd * 100)]
        assert m.vel == min(round(math.hypot(vn, ve) * 100), 65534)


def test_noisy_navigation_sensors_scatter_as_configured_about_the_truth(noisy_hil_log):
    sent, truth, _, _ = noisy_hil_log
    c = ImuConfig.noisy()
    mag_error, baro_error = [], []
    for t, m in sent["HIL_SENSOR"].items():
        s = truth[t]
        q = s["attitude"]
        field = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).inv().apply(MAG_NED_GAUSS)
        mag_error.append(np.array([m.xmag, m.ymag, m.zmag]) - field)
        h = HOME_ALT_M - s["position_ned_m"][2]
        baro_error.append(m.pressure_alt - h)
        # the pressure is the noisy altitude's; the temperature the true one's
        assert m.abs_pressure == pytest.approx(isa_pressure_hpa(m.pressure_alt), abs=2e-3)
        assert m.temperature == pytest.approx(15.0 - 0.0065 * h, abs=1e-4)
    mag_error, baro_error = np.array(mag_error), np.array(baro_error)  # 1500 ticks
    # white noise of the configured spread: the sample std within 10 %, mean about 0
    np.testing.assert_allclose(mag_error.std(axis=0), c.mag_noise_gauss, rtol=0.1)
    assert np.abs(mag_error.mean(axis=0)).max() < 4 * c.mag_noise_gauss / np.sqrt(1500)
    assert baro_error.std() == pytest.approx(c.baro_noise_m, rel=0.1)
    assert abs(baro_error.mean()) < 4 * c.baro_noise_m / np.sqrt(1500)
    # successive samples independent (white): lag-1 correlation near 0
    assert abs(np.corrcoef(baro_error[:-1], baro_error[1:])[0, 1]) < 0.1
    gps_error, vel_error = [], []
    for t, m in sent["HIL_GPS"].items():
        s = truth[t]
        north, east, down = s["position_ned_m"]
        north_error = math.radians(m.lat * 1e-7 - HOME_LAT_DEG) * EARTH_RADIUS_M - north
        gps_error.append([north_error, m.alt / 1000 - (HOME_ALT_M - down)])
        vel_error.append(np.array([m.vn, m.ve, m.vd]) / 100 - s["velocity_ned_m_s"])
    gps_error, vel_error = np.array(gps_error), np.array(vel_error)  # 30 fixes
    assert 0.5 * c.gps_noise_m < gps_error[:, 0].std() < 1.6 * c.gps_noise_m
    assert 0.5 * c.gps_noise_m < gps_error[:, 1].std() < 1.6 * c.gps_noise_m
    assert 0.5 * c.gps_velocity_noise_m_s < vel_error.std() < 1.6 * c.gps_velocity_noise_m_s


@pytest.mark.parametrize("which", ["exact", "noisy"])
def test_the_log_records_the_navigation_sensors_as_sent(which, request):
    sent, _, _, navigation = request.getfixturevalue(f"{which}_hil_log")
    assert len(navigation) == len(sent["HIL_SENSOR"]) == 1500
    for t, m in sent["HIL_SENSOR"].items():
        n = navigation[t]
        assert_single_of([m.xmag, m.ymag, m.zmag], n["mag_gauss"])
        assert_single_of(
            [m.abs_pressure, m.pressure_alt], [n["pressure_hpa"], n["pressure_altitude_m"]]
        )
        assert m.temperature == pytest.approx(n["temperature_c"], rel=1e-7)
    for t, m in sent["HIL_GPS"].items():
        gps = navigation[t]["gps"]
        # the log's 10 significant digits of a latitude are 1e-8 deg: the 1e-7 deg of
        # the wire may round the other way
        assert abs(m.lat - gps["latitude_deg"] * 1e7) <= 0.6
        assert abs(m.lon - gps["longitude_deg"] * 1e7) <= 0.6
        assert m.alt == round(gps["altitude_m"] * 1000)
        assert [m.vn, m.ve, m.vd] == [round(v * 100) for v in gps["velocity_ned_m_s"]]
