"""ilvs-export turns every bad input into a one-line message and exit status 1 (2 for bad usage),
never a crash, a traceback or a partial output file.

usage: cli_errors.py ILVS_EXPORT DEFAULT_MODEL_JSON WORK_DIR
"""

import json
import os
import subprocess
import sys

ilvs_export, default_model, work = sys.argv[1:4]
os.makedirs(work, exist_ok=True)
passed = failed = 0


def write(name, text):
    path = os.path.join(work, name)
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def expect(args, status, message):
    global passed, failed
    result = subprocess.run([ilvs_export, *args], capture_output=True, text=True)
    output = result.stdout + result.stderr
    if result.returncode == status and message in output:
        passed += 1
    else:
        failed += 1
        print(f"FAIL: ilvs-export {' '.join(args)}: status {result.returncode} (want {status}), output:\n{output}"
              f"want to see: {message}")


good_demos = ("# ilvs-demonstrations 1\n# lambda: 2\n# depth_m: 0.09116\n"
              "# camera_px: 1396.8 1396.8 960 540 1920 1080\n# desired_px: 730 770 1190 770 1190 310 730 310\n"
              "time_s,demo,e0_px,e1_px,e2_px,e3_px,e4_px,e5_px,e6_px,e7_px,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps\n")
bad_row = write("bad_row.csv", good_demos + "0,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0\n")
out = os.path.join(work, "never_written.json")
expect(["train", bad_row, "-o", out, "-k", "2"], 1, "bad_row.csv:7: expected 16 values, got 15")
expect(["train", write("not_demos.csv", "hello\n"), "-o", out], 1, "not_demos.csv:1: not an ilvs demonstration file")
one_demo = write("one_demo.csv", good_demos + "".join(f"{i * 0.1},0,{i},2,3,4,5,6,7,8,0.1,0,0,0,0,0\n" for i in range(5)))
expect(["select", one_demo], 1, "needs at least 2 demonstrations")
expect(["train", one_demo, "-o", out, "-k", "3"], 1, "samples")  # 5 samples, hundreds of parameters
expect(["train", one_demo, "-o", out, "-k", "many"], 1, "--components must be 'auto' or a whole number")
# ILVS+ samples are read by their own reader (the paper's GMM on their epsilon and rho*), errors and all.
expect(["train", write("bad_plus.csv", "# ilvs-plus-samples 2\nhello\n"), "-o", out], 1,
       "bad_plus.csv:2: metadata 'camera_px' is missing before the column header")
# train-plus reads only format 2 (the law's x and sensor estimate per sample): a format-1 file is refused by name.
expect(["train-plus", write("plus_format1.csv", "# ilvs-plus-samples 1\nhello\n"), "--base", default_model, "-o", out], 1,
       "plus_format1.csv:1: not an ILVS+ samples file: the first line must be '# ilvs-plus-samples 2'")
two_demos = write("two_demos.csv", good_demos + "".join(f"{i * 0.1},{i % 2},{i},2,3,4,5,6,7,8,0.1,0,0,0,0,0\n" for i in range(6)))
expect(["select", two_demos, "--folds", "1"], 1, "needs at least 2 folds")
if os.path.exists(out):
    failed += 1
    print("FAIL: a failed training wrote a model file")

model = json.load(open(default_model, encoding="utf-8"))
broken = dict(model, covariances=model["covariances"][:-1])
expect(["check", write("short.json", json.dumps(broken))], 1, "covariances: expected")
expect(["compile", write("garbage.json", "{\"format\": "), "-o", os.path.join(work, "x.hpp")], 1, "not valid JSON")
nan_model = json.dumps(model).replace(str(model["weights"][0]), "NaN", 1)
expect(["info", write("nan.json", nan_model)], 1, "not valid JSON")  # NaN is no JSON literal
expect(["check", default_model, "--header", write("edited.hpp", "// edited\n")], 1, "differs from what")
expect(["compile", default_model, "-o", os.path.join(work, "y.hpp"), "--name", "9bad"], 1, "must be a C++ identifier")
expect(["check", os.path.join(work, "missing.json")], 2, "does not exist")
expect(["frobnicate"], 2, "subcommand")
print(f"{passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
