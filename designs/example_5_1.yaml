name: example-5-1
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
structure:  feedforward
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:   {law: p_type, eta: 9.2, delay: 1}
verify:     {trials: 20, actual: null, noise: {output_std: 0, seed: 0}}
