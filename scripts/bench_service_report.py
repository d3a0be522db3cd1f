"""The figures of ``scripts/bench_service.py`` as a result file reports them
(ehfdi/results.py): which of its JSON object's entries are figures, their labels and goals."""

from typing import Any

from ehfdi.results import Figure

SOURCES = ["service", "dbc", "sim_node", "ehfdi/harness.py", "ehfdi/demo.py", "ehfdi/wiring.py",
           "scripts/bench_timing.py", "scripts/bench_service_report.py"]
STEP_GOAL_US = 100.0
LATENCY_GOAL_US = 1000.0
LOCKSTEP_GOAL_X = 3.0


def figures(result: dict[str, Any]) -> list[Figure]:
    """The per-sample costs, the real-time run's latency and deadlines, the lockstep speed."""
    step, handle, rt = result["pipeline_step"], result["service_node_handle"], result["realtime"]
    acc, rec, rt_rec = (result["pipeline_step_accommodating_l2"], result["recording"],
                        result["realtime_recording"])
    out = [
        Figure("pipeline_step_median_us", "Pipeline.step, median (healthy, closed loop)",
               step["median_us"], "us", f"<= {STEP_GOAL_US:g} us",
               step["median_us"] <= STEP_GOAL_US),
        Figure("pipeline_step_p99_us", "Pipeline.step, p99", step["p99_us"], "us"),
        Figure("pipeline_step_accommodating_median_us", "Pipeline.step while accommodating "
               "(L2, leakage compensation), median", None if acc is None else acc["median_us"],
               "us"),
        Figure("handle_median_us", "ServiceNode.handle (decode, step, encode), median",
               handle["median_us"], "us", headline=True),
        Figure("handle_p99_us", "ServiceNode.handle, p99", handle["p99_us"], "us"),
        Figure("recorder_hot_path_median_us", "recorder's cost on the hot path per frame, median",
               rec["hot_path"]["median_us"], "us"),
        Figure("realtime_latency_p50_us", f"real time over the virtual bus, {rt['seconds']:g} s: "
               "sensor -> command latency p50", rt["latency_p50_us"], "us"),
        Figure("realtime_latency_p99_us", f"real time over the virtual bus, {rt['seconds']:g} s: "
               "sensor -> command latency p99", rt["latency_p99_us"], "us",
               f"<= {LATENCY_GOAL_US:g} us", rt["latency_p99_us"] <= LATENCY_GOAL_US),
        Figure("realtime_missed_deadlines", "real time: missed 1 ms deadlines",
               rt["missed_deadlines"], "periods", "0", rt["missed_deadlines"] == 0),
        Figure("realtime_watchdog_trips", "real time: the node's watchdog trips",
               rt["watchdog_trips"], "trips", "0", rt["watchdog_trips"] == 0),
        Figure("realtime_fault_decisions", "real time: fault decisions on the healthy axis",
               rt["fault_decisions"], "decisions", "0", rt["fault_decisions"] == 0),
        Figure("thread_pingpong_median_us", "two-thread queue round trip (the machine's floor), "
               "median", result["thread_pingpong"]["median_us"], "us"),
        Figure("lockstep_realtime_factor", "lockstep demo loop, realtime factor",
               result["lockstep_realtime_factor"], "x", f">= {LOCKSTEP_GOAL_X:g}x",
               result["lockstep_realtime_factor"] >= LOCKSTEP_GOAL_X),
    ]
    if rt_rec is not None:
        out.append(Figure("realtime_recording_latency_p99_us", "real time with everything "
                          "recorded: latency p99", rt_rec["latency_p99_us"], "us",
                          f"<= {LATENCY_GOAL_US:g} us", rt_rec["latency_p99_us"] <= LATENCY_GOAL_US))
        out.append(Figure("realtime_recording_dropped", "real time with recording: records "
                          "dropped", rt_rec["recorder_dropped"], "records", "0",
                          rt_rec["recorder_dropped"] == 0))
    return out
