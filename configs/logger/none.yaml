# No scalar logs (results.json and the learning curve are still written).
backend: none
progress_bar: true
