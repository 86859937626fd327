//! The space robot of paper §2.2 (Fig. 3) with the parameters of Table 1.
//!
//! The base is fixed: its attitude is controlled, so the arm is a fixed-base manipulator
//! (§2.1, assumption 2). On the base stand six revolute links (yaw, pitch, pitch, roll,
//! pitch, roll, like an anthropomorphic arm with a roll-pitch-roll wrist); at q = 0 the arm
//! points straight up the world z axis. Link 6 carries the palm and four fingers of two
//! phalanges each, at 90° around the palm axis. Every joint has a torque motor.
//!
//! Table 1 in the extracted text ran its columns together ("Link 21.241.405, 0.005, 1.405").
//! The reading chosen for each row, as length (m) | mass (kg) | principal moments (kg·m²):
//!
//! | row | text | reading |
//! |---|---|---|
//! | Link 1 | `0.21.20.066, 0.069, 0.0246` | 0.2 · 1.2 · (0.066, 0.069, 0.0246) |
//! | Link 2 | `1.241.405, 0.005, 1.405` | 1.2 · 4 · (1.405, 0.005, 1.405) |
//! | Link 3 | `1.241.405, 0.005, 1.405` | 1.2 · 4 · (1.405, 0.005, 1.405) |
//! | Link 4 | `0.2510.076, 0.076, 0.0246` | 0.25 · 1 · (0.076, 0.076, 0.0246) |
//! | Link 5 | `0.3510.095, 0.088, 0.007` | 0.35 · 1 · (0.095, 0.088, 0.007) |
//! | Link 6 | `0.1510.037, 0.038, 0.009` | 0.15 · 1 · (0.037, 0.038, 0.009) |
//! | Finger segment 1, 2 | `11.60.496, 0.496, 0.011` | 1 · 1.6 · (0.496, 0.496, 0.011) |
//! | Target | `2 × 1 × 1406.386, 6.329, 5.640` | 2×1×1 · 40 · (6.386, 6.329, 5.640) |
//!
//! Lengths run one decimal place, like the masses of links 1 and 4–6, which keeps every row
//! split the same way. The principal moment that is smallest lies along each link's length;
//! for links 2 and 3 Table 1 lists it second (Iyy), so their inertial frame is turned to put
//! that axis along the link. Link 5's moments sit on the triangle inequality's edge
//! (0.088 + 0.007 = 0.095), which MuJoCo accepts.

/// Number of robot joints (6 arm + 8 finger) and actuators.
pub const NJ: usize = 14;
/// Number of arm joints.
pub const N_ARM: usize = 6;

/// One arm link: its joint and its Table 1 parameters.
#[derive(Debug, Clone, Copy)]
pub struct LinkSpec {
    pub body: &'static str,
    pub joint: &'static str,
    /// Length along the link, m (Table 1).
    pub length: f64,
    /// Mass, kg (Table 1).
    pub mass: f64,
    /// Principal moments of inertia about the centre of mass, kg·m² (Table 1).
    pub inertia: [f64; 3],
    /// MuJoCo quaternion of the principal axes in the body frame.
    pub inertia_quat: [f64; 4],
    /// Joint axis in the body frame.
    pub axis: [f64; 3],
    /// Joint range, degrees.
    pub range_deg: [f64; 2],
    /// Motor torque limit, N·m.
    pub torque_limit: f64,
    /// Radius of the collision capsule, m.
    pub radius: f64,
}

const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];
/// +90° about x: the principal y axis of links 2 and 3 becomes the link's z axis.
const Y_ALONG_Z: [f64; 4] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
];

/// The base joint's range as the arm is built, ±degrees ([`ARM`]`[0]`); a task may widen it
/// (`TaskConfig::base_range_deg`).
pub const BASE_RANGE_DEG: f64 = ARM[0].range_deg[1];

/// The arm joints' ranges, degrees: [`ARM`]'s, with the base joint's ±`base_range_deg`.
pub fn arm_ranges_deg(base_range_deg: f64) -> [[f64; 2]; 6] {
    std::array::from_fn(|k| {
        if k == 0 {
            [-base_range_deg, base_range_deg]
        } else {
            ARM[k].range_deg
        }
    })
}

/// The six arm links, base to wrist. Torque limits are chosen for slow (≈0.15 rad/s, §4.2)
/// motion of a 26 kg arm carrying a 40 kg target: 60 N·m at the shoulder gives about
/// 0.2–0.4 rad/s² with the arm stretched.
pub const ARM: [LinkSpec; 6] = [
    LinkSpec {
        body: "link1",
        joint: "arm_joint1",
        length: 0.2,
        mass: 1.2,
        inertia: [0.066, 0.069, 0.0246],
        inertia_quat: IDENTITY,
        axis: [0.0, 0.0, 1.0],
        range_deg: [-180.0, 180.0],
        torque_limit: 60.0,
        radius: 0.10,
    },
    LinkSpec {
        body: "link2",
        joint: "arm_joint2",
        length: 1.2,
        mass: 4.0,
        inertia: [1.405, 0.005, 1.405],
        inertia_quat: Y_ALONG_Z,
        axis: [0.0, 1.0, 0.0],
        range_deg: [-120.0, 120.0],
        torque_limit: 60.0,
        radius: 0.07,
    },
    LinkSpec {
        body: "link3",
        joint: "arm_joint3",
        length: 1.2,
        mass: 4.0,
        inertia: [1.405, 0.005, 1.405],
        inertia_quat: Y_ALONG_Z,
        axis: [0.0, 1.0, 0.0],
        range_deg: [-160.0, 160.0],
        torque_limit: 40.0,
        radius: 0.06,
    },
    LinkSpec {
        body: "link4",
        joint: "arm_joint4",
        length: 0.25,
        mass: 1.0,
        inertia: [0.076, 0.076, 0.0246],
        inertia_quat: IDENTITY,
        axis: [0.0, 0.0, 1.0],
        range_deg: [-180.0, 180.0],
        torque_limit: 20.0,
        radius: 0.06,
    },
    LinkSpec {
        body: "link5",
        joint: "arm_joint5",
        length: 0.35,
        mass: 1.0,
        inertia: [0.095, 0.088, 0.007],
        inertia_quat: IDENTITY,
        axis: [0.0, 1.0, 0.0],
        range_deg: [-125.0, 125.0],
        torque_limit: 20.0,
        radius: 0.06,
    },
    LinkSpec {
        body: "link6",
        joint: "arm_joint6",
        length: 0.15,
        mass: 1.0,
        inertia: [0.037, 0.038, 0.009],
        inertia_quat: IDENTITY,
        axis: [0.0, 0.0, 1.0],
        range_deg: [-180.0, 180.0],
        torque_limit: 10.0,
        radius: 0.06,
    },
];

/// A finger phalanx (Table 1, "Finger Segment 1" and "Finger Segment 2").
#[derive(Debug, Clone, Copy)]
pub struct SegmentSpec {
    pub length: f64,
    pub mass: f64,
    pub inertia: [f64; 3],
    pub range_deg: [f64; 2],
    pub torque_limit: f64,
    pub radius: f64,
}

/// Proximal phalanx. Its joint turns the finger outward for positive angles, so closing
/// lowers θ_i1 (§4.2: "the angle of the first segment of each finger decreases").
pub const SEGMENT1: SegmentSpec = SegmentSpec {
    length: 1.0,
    mass: 1.6,
    inertia: [0.496, 0.496, 0.011],
    range_deg: [-40.0, 60.0],
    torque_limit: 10.0,
    radius: 0.05,
};
/// Distal phalanx. Its joint curls the finger inward for positive angles, so closing raises
/// θ_i2 and r_g = Σ(θ_i2 − θ_i1) grows as the gripper encloses (§3.6).
pub const SEGMENT2: SegmentSpec = SegmentSpec {
    length: 1.0,
    mass: 1.6,
    inertia: [0.496, 0.496, 0.011],
    range_deg: [-10.0, 120.0],
    torque_limit: 10.0,
    radius: 0.045,
};

/// Number of fingers, spaced 90° around the palm axis.
pub const FINGERS: usize = 4;
/// Distance of each finger's first joint from the palm axis, m.
pub const FINGER_BASE_RADIUS: f64 = 0.2;
/// Palm disc radius and half thickness, m.
pub const PALM_RADIUS: f64 = 0.24;
pub const PALM_HALF_THICKNESS: f64 = 0.03;
/// The grasp centre lies this far along {E}'s z axis from the palm, m: the point that is
/// brought to the planned grasp point P.
pub const GRASP_CENTER_OFFSET: f64 = 0.45;
/// Finger angles of the open hand, rad: spread outward, distal phalanx straight.
pub const OPEN_FINGER: [f64; 2] = [0.9, 0.0];
/// Arm joint speed at which a joint's viscous damping balances its full motor torque, rad/s.
///
/// Space-arm joints run through high-ratio harmonic drives whose output-side viscous friction is
/// large. Each arm joint's damping is set to its torque limit divided by this speed, so a
/// saturated motor settles near 0.3 rad/s: twice the 0.15 rad/s the paper's captures stay under,
/// which leaves the controller headroom while no torque command can whip the arm into the target.
/// (With a uniform 2 N·m·s/rad, random torques reached 3.8 rad/s and pushed the target away
/// within 15 s: `capture env rollout --policy random --scenario fig11`.)
pub const ARM_FREE_SPEED: f64 = 0.3;
/// Viscous damping of the finger joints, N·m·s/rad, and the rotor armature, kg·m².
pub const FINGER_DAMPING: f64 = 0.5;
pub const ARM_ARMATURE: f64 = 0.1;
pub const FINGER_ARMATURE: f64 = 0.01;
/// Half extents of the servicer's base body, m; the arm stands on its top face at the origin.
pub const BASE_HALF_EXTENTS: [f64; 3] = [0.5, 0.5, 0.5];

/// Body and joint names of finger `i` (1-based), segment `j` (1 or 2).
pub fn finger_body(i: usize, j: usize) -> String {
    format!("finger{i}_segment{j}")
}
pub fn finger_joint(i: usize, j: usize) -> String {
    format!("finger{i}_joint{j}")
}

/// The 14 joint names in actuator order: arm 1–6, then finger 1 joint 1, finger 1 joint 2, …
pub fn joint_names() -> Vec<String> {
    let mut names: Vec<String> = ARM.iter().map(|link| link.joint.to_string()).collect();
    for i in 1..=FINGERS {
        for j in 1..=2 {
            names.push(finger_joint(i, j));
        }
    }
    names
}

/// Torque limits (N·m) in actuator order.
pub fn torque_limits() -> Vec<f64> {
    let mut limits: Vec<f64> = ARM.iter().map(|link| link.torque_limit).collect();
    for _ in 0..FINGERS {
        limits.push(SEGMENT1.torque_limit);
        limits.push(SEGMENT2.torque_limit);
    }
    limits
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}
fn v4(v: [f64; 4]) -> String {
    format!("{} {} {} {}", v[0], v[1], v[2], v[3])
}

/// Joint damping used by the model; zero for energy-conservation checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    /// Per arm joint, N·m·s/rad.
    pub arm: [f64; 6],
    /// Every finger joint, N·m·s/rad.
    pub finger: f64,
}

impl Default for Damping {
    /// Arm joint k: torque limit ÷ [`ARM_FREE_SPEED`]; fingers: [`FINGER_DAMPING`].
    fn default() -> Self {
        Self {
            arm: std::array::from_fn(|k| ARM[k].torque_limit / ARM_FREE_SPEED),
            finger: FINGER_DAMPING,
        }
    }
}

/// `<default>` classes of the robot: joint classes hold damping, armature and range limits.
/// Every geom is a primitive that serves both for collision and for display, so it sits in
/// group 2, which stock viewers show; robot geoms collide only with the target (contype 1,
/// conaffinity 2), never with each other. Finger pads win contact parameter mixing
/// (`priority="1"`) and carry their own solref/solimp/friction.
pub fn defaults_xml(damping: Damping) -> String {
    format!(
        r#"    <default class="robot">
      <geom contype="1" conaffinity="2" group="2" rgba="0.75 0.77 0.8 1" friction="0.8 0.01 0.0001"/>
      <default class="arm_joint">
        <joint armature="{arm_a}" limited="true"/>
      </default>
      <default class="finger_joint">
        <joint damping="{fin_d}" armature="{fin_a}" limited="true"/>
      </default>
      <default class="finger_pad">
        <geom priority="1" condim="4" friction="1.2 0.02 0.001" solref="0.005 1" solimp="0.95 0.99 0.001" rgba="0.2 0.25 0.3 1"/>
      </default>
    </default>
"#,
        arm_a = ARM_ARMATURE,
        fin_d = damping.finger,
        fin_a = FINGER_ARMATURE,
    )
}

/// The base and the arm, as children of `<worldbody>`, with the base joint's range
/// ±`base_range_deg`.
pub fn worldbody_xml(damping: Damping, base_range_deg: f64) -> String {
    let mut xml = String::new();
    let b = BASE_HALF_EXTENTS;
    xml.push_str(&format!(
        "    <body name=\"base\" pos=\"0 0 {}\" childclass=\"robot\">\n      <geom name=\"base\" type=\"box\" size=\"{}\" rgba=\"0.85 0.7 0.3 1\"/>\n    </body>\n",
        -b[2],
        v3(b)
    ));
    let mut indent = String::from("    ");
    let mut offset = 0.0;
    let ranges = arm_ranges_deg(base_range_deg);
    for ((link, arm_d), [lo, hi]) in ARM.iter().zip(damping.arm).zip(ranges) {
        xml.push_str(&format!(
            "{indent}<body name=\"{body}\" pos=\"0 0 {offset}\" childclass=\"robot\">\n\
             {indent}  <inertial pos=\"0 0 {half}\" quat=\"{iq}\" mass=\"{mass}\" diaginertia=\"{inertia}\"/>\n\
             {indent}  <joint name=\"{joint}\" class=\"arm_joint\" type=\"hinge\" damping=\"{arm_d}\" axis=\"{axis}\" range=\"{lo} {hi}\"/>\n\
             {indent}  <geom name=\"{body}\" type=\"capsule\" fromto=\"0 0 0 0 0 {len}\" size=\"{radius}\"/>\n",
            body = link.body,
            half = link.length / 2.0,
            iq = v4(link.inertia_quat),
            mass = link.mass,
            inertia = v3(link.inertia),
            joint = link.joint,
            axis = v3(link.axis),
            len = link.length,
            radius = link.radius,
        ));
        offset = link.length;
        indent.push_str("  ");
    }
    xml.push_str(&hand_xml(&indent, ARM[5].length));
    for _ in ARM.iter() {
        indent.truncate(indent.len() - 2);
        xml.push_str(&format!("{indent}</body>\n"));
    }
    xml
}

/// Palm, sites and fingers, inside link 6 whose top is at `top` along its z axis.
fn hand_xml(indent: &str, top: f64) -> String {
    let palm_z = top + PALM_HALF_THICKNESS;
    let palm_face = top + 2.0 * PALM_HALF_THICKNESS;
    let mut xml = format!(
        "{indent}<geom name=\"palm\" type=\"cylinder\" pos=\"0 0 {palm_z}\" size=\"{PALM_RADIUS} {PALM_HALF_THICKNESS}\" rgba=\"0.3 0.35 0.4 1\"/>\n\
         {indent}<site name=\"ee\" pos=\"0 0 {palm_face}\" size=\"0.03\" rgba=\"1 0 0 1\"/>\n\
         {indent}<site name=\"grasp_center\" pos=\"0 0 {gc}\" size=\"0.03\" rgba=\"0 1 0 1\"/>\n",
        gc = palm_face + GRASP_CENTER_OFFSET,
    );
    for i in 1..=FINGERS {
        let angle = std::f64::consts::FRAC_PI_2 * (i - 1) as f64;
        let (s, c) = angle.sin_cos();
        let (hs, hc) = (angle / 2.0).sin_cos();
        let [lo1, hi1] = SEGMENT1.range_deg;
        let [lo2, hi2] = SEGMENT2.range_deg;
        xml.push_str(&format!(
            "{indent}<body name=\"{b1}\" pos=\"{x} {y} {palm_face}\" quat=\"{hc} 0 0 {hs}\">\n\
             {indent}  <inertial pos=\"0 0 {h1}\" mass=\"{m1}\" diaginertia=\"{i1}\"/>\n\
             {indent}  <joint name=\"{j1}\" class=\"finger_joint\" type=\"hinge\" axis=\"0 1 0\" range=\"{lo1} {hi1}\"/>\n\
             {indent}  <geom name=\"{b1}\" type=\"capsule\" fromto=\"0 0 0 0 0 {l1}\" size=\"{r1}\"/>\n\
             {indent}  <body name=\"{b2}\" pos=\"0 0 {l1}\">\n\
             {indent}    <inertial pos=\"0 0 {h2}\" mass=\"{m2}\" diaginertia=\"{i2}\"/>\n\
             {indent}    <joint name=\"{j2}\" class=\"finger_joint\" type=\"hinge\" axis=\"0 -1 0\" range=\"{lo2} {hi2}\"/>\n\
             {indent}    <geom name=\"{b2}\" class=\"finger_pad\" type=\"capsule\" fromto=\"0 0 0 0 0 {l2}\" size=\"{r2}\"/>\n\
             {indent}    <site name=\"finger{i}_tip\" pos=\"0 0 {l2}\" size=\"0.02\"/>\n\
             {indent}  </body>\n\
             {indent}</body>\n",
            b1 = finger_body(i, 1),
            b2 = finger_body(i, 2),
            j1 = finger_joint(i, 1),
            j2 = finger_joint(i, 2),
            x = FINGER_BASE_RADIUS * c,
            y = FINGER_BASE_RADIUS * s,
            h1 = SEGMENT1.length / 2.0,
            h2 = SEGMENT2.length / 2.0,
            m1 = SEGMENT1.mass,
            m2 = SEGMENT2.mass,
            i1 = v3(SEGMENT1.inertia),
            i2 = v3(SEGMENT2.inertia),
            l1 = SEGMENT1.length,
            l2 = SEGMENT2.length,
            r1 = SEGMENT1.radius,
            r2 = SEGMENT2.radius,
        ));
    }
    xml
}

/// `<contact><exclude>` pairs: the palm (on link 6) never collides with the distal phalanges
/// it cannot reach anyway, and parent–child pairs are already filtered by MuJoCo.
pub fn contact_xml() -> String {
    let mut xml = String::from("  <contact>\n");
    for i in 1..=FINGERS {
        xml.push_str(&format!(
            "    <exclude body1=\"link6\" body2=\"{}\"/>\n",
            finger_body(i, 2)
        ));
    }
    xml.push_str("  </contact>\n");
    xml
}

/// One torque motor per joint, with `ctrlrange` = ± the joint's torque limit (N·m).
pub fn actuator_xml() -> String {
    let mut xml = String::from("  <actuator>\n");
    for (name, limit) in joint_names().iter().zip(torque_limits()) {
        xml.push_str(&format!(
            "    <motor name=\"{name}\" joint=\"{name}\" gear=\"1\" ctrllimited=\"true\" ctrlrange=\"{lo} {limit}\"/>\n",
            lo = -limit
        ));
    }
    xml.push_str("  </actuator>\n");
    xml
}
