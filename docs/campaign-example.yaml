# A campaign spec (docs/campaign.md): 2 scenarios x 50 seeds x 2 x 2 x 2 = 800 flights.
#   ivpose campaign docs/campaign-example.yaml --out results/grid
name: paper-grid
scenarios: [paper, paper-clean]     # ivpose.sim.simulate.SCENARIOS
seeds: {first: 0, count: 50}        # or a count (seeds: 50 = 0..49), or a list [3, 17, 42]
grid:                               # each key: one value or a list; the product is run
  duration: 20                      # s of the 77 s flight; null: all of it
  pixel_bound: [4.5, 6.0]           # px (null: the scenario's 4.5)
  altitude_bound: [0.001, 0.05]     # m (null: 0.001)
  eps: [0.02, 0.02, 0.5]            # paving precision x_m, y_m, yaw_deg; several: a list of triples
  fault_policy: [restart, relax]    # restart, retry, relax, strict-prediction
  camera: null                      # null: the scenario's; paper or distorted
  n_landmarks: null                 # null: all of the scenario's; N: its first N
baselines: true                     # also run the EKF and PnP (default true)
keep_datasets: false                # also write each simulated flight (default false)
