# The filter's NEES and NIS over 100 seeds of the matched VO error model (uavpose demo --slow-error map),
# through uavpose batch:  uavpose batch benchmarks/batch_map_consistency.yaml --out map100
# The consistency over all runs is printed and written to map100/consistency.json.
simulations:
  - {scenario: paper-outdoor, seeds: 0-99, slow_error: map}
reports: false
