# activetrack against `activetrack fake-hsr` (same HSR topics; flat-colour RGB, ground truth on a debug topic).
# Use: activetrack run --ros --params assets/fake_hsr_params.yaml --world lab
activetrack:
  ros__parameters:
    topics:
      ground_truth: /activetrack/fake_hsr/ground_truth
    detector:
      kind: color
