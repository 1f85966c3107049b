#!/usr/bin/env python3
"""Time ONNX Runtime on ONNX files at batch 1, as the anchor that `facepilot bench model` compares
its engine with in the same run (it calls this script).

  pip install onnxruntime numpy      # once, or scripts/setup.sh --bench
  python3 scripts/ort_bench.py [--threads 2] [--runs 50] [--warmup 10] [--json] FILE.onnx...

Each file is timed on a standard-normal input of its own (static) input shape and reported
under its file name without `.onnx`: the median and p90 latency in milliseconds.

With `--serve`, it loads the files and then answers lines `NAME RUNS` on stdin with one JSON
line of that many timed runs (ms) each: `facepilot bench model` alternates rounds of its own
cases with rounds of these, so that both see the same load on a shared machine.
"""
import argparse, json, os, statistics, sys, time

import numpy as np
import onnxruntime as ort


def session(path, threads):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    feed = {inp.name: np.random.default_rng(0).standard_normal(shape, dtype=np.float32)}
    return sess, feed, shape


def timed(sess, feed, runs):
    ms = []
    for _ in range(runs):
        t0 = time.perf_counter()
        sess.run(None, feed)
        ms.append((time.perf_counter() - t0) * 1e3)
    return ms


def serve(files, threads, warmup):
    models = {}
    for f in files:
        sess, feed, _ = session(f, threads)
        timed(sess, feed, warmup)
        models[os.path.basename(f)[: -len(".onnx")]] = (sess, feed)
    print(json.dumps({"ready": sorted(models), "onnxruntime": ort.__version__}), flush=True)
    for line in sys.stdin:
        name, runs = line.split()
        sess, feed = models[name]
        print(json.dumps(timed(sess, feed, int(runs))), flush=True)


def time_model(path, threads, runs, warmup):
    sess, feed, shape = session(path, threads)
    timed(sess, feed, warmup)
    ms = sorted(timed(sess, feed, runs))
    return {"median_ms": statistics.median(ms), "p90_ms": ms[int(0.9 * (len(ms) - 1))], "runs": runs,
            "input": shape, "onnxruntime": ort.__version__}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--serve", action="store_true")
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    if a.serve:
        return serve(a.files, a.threads, a.warmup)
    res = {os.path.basename(f)[: -len(".onnx")]: time_model(f, a.threads, a.runs, a.warmup) for f in a.files}
    if a.json:
        print(json.dumps(res))
    else:
        for n, r in res.items():
            print(f"{n:22s} median {r['median_ms']:7.2f} ms  p90 {r['p90_ms']:7.2f} ms  ({r['runs']} runs)")


if __name__ == "__main__":
    main()
