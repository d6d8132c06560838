"""Compare PD computed torque with the paper's adaptive controller on the paper's PUMA set-up.

Run: python examples/compare_controllers.py
"""

import pinadapt

for payload in (0.0, 1.15, 2.3):
    for controller, options in (("pd", {}), ("adaptive", {"units": "si"}), ("adaptive", {"units": "deg"})):
        result = pinadapt.run(controller=controller, payload=payload, options=options)
        m = pinadapt.compute_metrics(result)
        label = f"{controller} {options.get('units', '')}".strip()
        errors = " ".join(f"{e:8.4f}" for e in m.max_error_deg)
        print(f"payload {payload:4.2f} kg  {label:<14} max |e| [deg] {errors}  saturated steps {m.saturated_steps}")
