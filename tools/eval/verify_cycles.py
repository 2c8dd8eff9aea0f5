"""Checks peer_cycles.py's scene conversion: Cycles against the analytic scenes and the Mitsuba references.

Usage: python tools/eval/verify_cycles.py [--quick]      (a Python with pip `bpy`, e.g. /opt/bpyenv/bin/python)

  test_furnace, test_area, test_spot: the image's mean radiance against extras.expected_mean_radiance
      (the values tools/eval/verify.py checks Mitsuba against), tolerance 0.5% (furnace: 1%)
  room, cornell, mirror, hall: the mean luminance of a plain Cycles render against tests/ref/<scene>.exr
      (Mitsuba, 4096 spp) at 64 spp, tolerance 1% -- mirror checks the Glossy BSDF without Fresnel, hall the spots
A unit error shows as a factor (683, 4pi, pi), a two-sided emitter as up to 2x, a Fresnel mirror as a few
per cent low on mirror. Exits non-zero if any check fails. --quick uses a quarter of the samples.
"""
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402
import peer_cycles as pc  # noqa: E402


def mean_render(scene, spp, td, threads):
    pc.build_scene(ec.scene_path(scene), None, threads)
    out = os.path.join(td, scene + ".exr")
    t = time.perf_counter()
    pc.render(spp, 7, False, out)
    return ec.read_exr(out), time.perf_counter() - t


def main():
    quick = "--quick" in sys.argv
    q = 4 if quick else 1
    out = pc.csv_stdout()
    ok = True
    with tempfile.TemporaryDirectory() as td:
        for scene, spp, tol in (("test_furnace", 256, 1e-2), ("test_area", 4096, 5e-3), ("test_spot", 64, 5e-3)):
            img, dt = mean_render(scene, spp // q, td, 2)
            exp = ec.load_gltf(ec.scene_path(scene))["extras"]["expected_mean_radiance"]
            got = float(img.mean())
            good = abs(got / exp - 1) < tol
            ok &= good
            print("%-13s expected %.5f  cycles %.5f  rel.err %+.2e  (%d spp, %.1fs, tol %.0e)  %s"
                  % (scene, exp, got, got / exp - 1, spp // q, dt, tol, "OK" if good else "FAIL"), file=out, flush=True)
        for scene, spp in (("room", 64), ("cornell", 64), ("mirror", 64), ("hall", 64)):
            img, dt = mean_render(scene, spp // q, td, 2)
            ref = ec.read_exr(os.path.join(ec.REF_DIR, scene + ".exr"))
            m = pc.score(img, ref)
            r = m["mean_lum_ratio"]
            good = abs(r - 1) < 1e-2
            ok &= good
            print("%-13s mean-luminance ratio against the Mitsuba reference %.4f  relMSE %.5f  (%d spp, %.1fs, tol 1e-2)  %s"
                  % (scene, r, m["relmse"], spp // q, dt, "OK" if good else "FAIL"), file=out, flush=True)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
