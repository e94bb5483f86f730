"""The text of a finished run's safety report (``swarmshape check``), from its summary."""

from __future__ import annotations

from swarmshape.safety.filter_log import describe as describe_filter

__all__ = ["format_safety"]


def _fmt(value, unit, digits=2):
    return "-" if value is None else f"{value:.{digits}f} {unit}"


def format_safety(summary: dict) -> str:
    """A drone-show designer's pre-flight report: limits, closest pairs (when, where), extremes."""
    safety = summary["safety"]
    limits = safety["limits"]
    lines = [f"safety report: {summary['scenario']} (seed {summary['seed']}, {summary['n_drones']} drones, "
             f"{'completed' if summary['completed'] else 'STOPPED EARLY: ' + str(summary.get('stop_reason'))})",
             f"verdict: {'PASS' if safety['passed'] else 'FAIL'}", "", "limits:"]
    shown = {
        "separation": (f">= {limits['distance_m']:g} m" + _metric(limits), _fmt(safety["min_separation_m"], "m")
                       + f" at t = {safety['min_separation_at_s']:.2f} s, drones {safety['closest_pair']}"),
        "speed": (f"<= {limits['max_speed_mps']} m/s", _fmt(safety["max_speed"]["value_mps"], "m/s")
                  + f" (drone {safety['max_speed']['drone']} at t = {safety['max_speed']['at_s']:.2f} s)"),
        "acceleration": (f"<= {limits['max_accel_mps2']} m/s^2", _fmt(safety["max_accel"]["value_mps2"], "m/s^2")),
        "altitude_floor": (f">= {limits['min_altitude_m']} m", _fmt(safety["min_altitude"]["value_m"], "m")
                           + f" (drone {safety['min_altitude']['drone']})"),
        "altitude_ceiling": (f"<= {limits['max_altitude_m']} m", _fmt(safety["max_altitude"]["value_m"], "m")
                             + f" (drone {safety['max_altitude']['drone']})"),
    }
    falling = safety.get("falling")
    if falling is not None:  # lost drones against the flying ones
        shown["separation_falling"] = (f">= {limits['distance_m']:g} m", _fmt(falling["min_separation_m"], "m")
                                       + f" at t = {falling['min_separation_at_s']:.2f} s, drones "
                                       f"{falling['closest_pair']} (lost to flying)")
    width = max(17, *map(len, shown))
    for name, (limit, seen) in shown.items():
        verdict = safety["checks"].get(name)
        mark = "not checked" if verdict is None else ("pass" if verdict else "FAIL")
        lines.append(f"  {name:<{width}} {mark:<12} limit {limit:<18} seen {seen}")
    lines += ["", f"pairs closer than {limits['distance_m']:g} m: {safety['close_pairs']}"
              + (f" (closest {len(safety['closest_pairs'])} listed)" if safety["closest_pairs"] else "")]
    lines += _pair_lines(safety["closest_pairs"])
    if falling is not None:
        ground = "-" if falling["ground_z_m"] is None else f"z = {falling['ground_z_m']:g} m"
        lines += ["", f"lost drones: {len(falling['lost_drones'])}, falling to the ground at {ground}, "
                      f"{falling['on_ground']} on it at the end; within {limits['distance_m']:g} m of a flying drone: "
                      f"{falling['close_pairs']}" + (f" (closest {len(falling['closest_pairs'])} listed)"
                                                     if falling["closest_pairs"] else "")]
        lines += _pair_lines(falling["closest_pairs"])
    if safety.get("non_finite_position"):
        bad = safety["non_finite_position"]
        lines.append(f"non-finite position: drones {bad['drones']} at t = {bad['at_s']:.2f} s (separation fails)")
    actuators = summary.get("actuators")
    if actuators:
        lines += ["", "actuators (X-quadrotor, thrust m(a + g) of what flew):",
                  f"  max rotor speed   {actuators['max_rotor_speed_radps']:.0f} rad/s of "
                  f"{actuators['rotor_speed_limit_radps']:.0f} (drone {actuators['max_rotor_speed_drone']} at "
                  f"t = {_fmt(actuators['max_rotor_speed_at_s'], 's')})",
                  f"  saturated         {100 * actuators['saturated_fraction']:.2f} % of drone-steps "
                  f"({actuators['saturated_drone_steps']} of {actuators['drone_steps']})",
                  f"  max tilt          {actuators['max_tilt_deg']:.1f} deg (drone {actuators['max_tilt_drone']} at "
                  f"t = {_fmt(actuators['max_tilt_at_s'], 's')})"]
        if "cut_fraction" in actuators:
            change = ("flown minus commanded (drag and attitude lag included)"
                      if actuators.get("cut_measures") == "flown" else "cut")
            lines.append(f"  commands cut      {100 * actuators['cut_fraction']:.2f} % of drone-steps by the thrust cone "
                         f"({actuators['cut_drone_steps']}); {change}: mean {actuators['mean_cut_mps2']:.2f} m/s², "
                         f"largest {actuators['max_cut_mps2']:.2f} m/s² (drone {actuators['max_cut_drone']} at "
                         f"t = {_fmt(actuators['max_cut_at_s'], 's')})")
    if "safety_filter" in summary:
        lines += [""] + describe_filter(summary["safety_filter"], summary.get("safety_filter_ms"))
    for plan in summary.get("transitions", []):
        lines.append(f"safe transition at {plan['at_s']:.2f} s: {plan['route']}, {plan['duration_s']:.1f} s, CAPT "
                     f"precondition {'holds' if plan['capt_precondition'] else 'FAILS'}" + _tracking(plan))
    for fault in summary.get("faults", []):
        what = f"lost {fault['lost']}" if fault["lost"] else f"drone {fault['new_leader']} promoted to leader"
        lines.append(f"fault at {fault['at_s']:.2f} s: {what}; recovered after {_fmt(fault['recovery_s'], 's')}")
    return "\n".join(lines)


def _pair_lines(pairs) -> list[str]:
    lines = []
    for pair in pairs:
        where = ", ".join(f"{x:.1f}" for x in pair["where_m"])
        lines.append(f"  drones {pair['drones'][0]:>4} & {pair['drones'][1]:<4} {pair['min_distance_m']:7.2f} m "
                     f"at t = {pair['min_at_s']:7.2f} s (first under at {pair['first_at_s']:.2f} s) near ({where}) m")
    return lines


def _tracking(plan: dict) -> str:
    """How far the vehicles were from the plan's reference, and whether its proof covers that."""
    tracking, spread = plan.get("max_tracking_error_m"), plan.get("max_tracking_spread_m")
    if tracking is None:
        return ""
    text = f"; worst tracking error {tracking:.3f} m"
    tolerated = plan.get("tolerated_spread_m")
    if spread is None or tolerated is None:
        return text + " (the proof assumes 0)"
    covered = "within" if spread <= tolerated else "BEYOND"
    return text + f", spread {spread:.3f} m, {covered} the {tolerated:.3f} m the proof tolerates"


def _metric(limits: dict) -> str:
    """How separation is measured, when it is not Euclidean (``vertical_scale`` s != 1)."""
    scale = limits.get("vertical_scale", 1.0)
    return "" if scale == 1.0 else f" (downwash metric sqrt(dx² + dy² + (dz/{scale:g})²))"
