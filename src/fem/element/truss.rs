//! The two-node truss or cable, total Lagrangian: `N = E A (l / L0 - 1)` (engineering strain of
//! the chord), energy `E A L0 (l / L0 - 1)^2 / 2`; a cable (`tension_only`) carries no
//! compression. Small strain: `N = E A / L0 n . (u_b - u_a)` along the reference direction.

/// The chord of a truss at displacements `u`: its direction, reference and current lengths and
/// strain; `None` if the truss has zero reference length.
struct Chord {
    direction: [f64; 3],
    length0: f64,
    length: f64,
    strain: f64,
}

fn chord(x: [[f64; 3]; 2], u: [[f64; 3]; 2], finite: bool) -> Option<Chord> {
    let reference: [f64; 3] = std::array::from_fn(|i| x[1][i] - x[0][i]);
    let length0 = norm(reference);
    if length0 <= 0.0 {
        return None;
    }
    let (chord, length) = if finite {
        let c: [f64; 3] = std::array::from_fn(|i| reference[i] + u[1][i] - u[0][i]);
        let l = norm(c);
        (c, l)
    } else {
        (reference, length0)
    };
    let direction: [f64; 3] = std::array::from_fn(|i| chord[i] / length.max(f64::MIN_POSITIVE));
    let strain = if finite {
        length / length0 - 1.0
    } else {
        (0..3)
            .map(|i| direction[i] * (u[1][i] - u[0][i]))
            .sum::<f64>()
            / length0
    };
    Some(Chord {
        direction,
        length0,
        length,
        strain,
    })
}

/// The axial force (N, tension positive; 0 for a slack cable) of a truss at displacements `u`;
/// `None` if the truss has zero reference length.
pub fn axial_force(
    x: [[f64; 3]; 2],
    u: [[f64; 3]; 2],
    area: f64,
    modulus: f64,
    tension_only: bool,
    finite: bool,
) -> Option<f64> {
    let c = chord(x, u, finite)?;
    Some(axial(c.strain, modulus * area, tension_only))
}

/// `E A` times the strain, or 0 for a cable in compression.
fn axial(strain: f64, ea: f64, tension_only: bool) -> f64 {
    if tension_only && strain < 0.0 {
        0.0
    } else {
        ea * strain
    }
}

/// Force (6: node a then node b) and stiffness (6x6 row-major) of a truss at displacements `u`.
/// Returns `(energy, force, stiffness)`; `None` if the truss has zero reference length.
pub fn evaluate(
    x: [[f64; 3]; 2],
    u: [[f64; 3]; 2],
    area: f64,
    modulus: f64,
    tension_only: bool,
    finite: bool,
) -> Option<(f64, [f64; 6], [f64; 36])> {
    let Chord {
        direction,
        length0,
        length,
        strain,
    } = chord(x, u, finite)?;
    let ea = modulus * area;
    let slack = tension_only && strain < 0.0;
    let axial = axial(strain, ea, tension_only);
    let energy = if slack {
        0.0
    } else {
        0.5 * ea * length0 * strain * strain
    };
    let mut force = [0.0; 6];
    for i in 0..3 {
        force[i] = -axial * direction[i];
        force[3 + i] = axial * direction[i];
    }
    // Block k = (EA/L0) n n^T + (N / l) (I - n n^T) (the second term only with NLGEOM).
    let material = if slack { 0.0 } else { ea / length0 };
    let geometric = if finite && length > 0.0 {
        axial / length
    } else {
        0.0
    };
    let mut stiffness = [0.0; 36];
    for i in 0..3 {
        for j in 0..3 {
            let nn = direction[i] * direction[j];
            let delta = if i == j { 1.0 } else { 0.0 };
            let k = material * nn + geometric * (delta - nn);
            stiffness[i * 6 + j] = k;
            stiffness[(i + 3) * 6 + j + 3] = k;
            stiffness[i * 6 + j + 3] = -k;
            stiffness[(i + 3) * 6 + j] = -k;
        }
    }
    Some((energy, force, stiffness))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
