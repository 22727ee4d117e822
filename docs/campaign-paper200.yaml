# The example of docs/campaign.md: the 200 flights of the quick form
#   ivpose campaign --scenario paper --seeds 200 --duration 10 --out results/paper200
# (same parameters, same task ids: skipped when run into the same folder) plus paper-clean.
#   ivpose campaign docs/campaign-paper200.yaml --out results/paper200
name: paper-200
scenarios: [paper, paper-clean]
seeds: 200
grid:
  duration: 10
