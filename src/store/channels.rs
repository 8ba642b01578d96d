//! The stored channels of each device: one name per signal, the order fixed per session (the
//! session row lists the names, so a later change of this table cannot misread old data).

use crate::engine::core::EngineSample;
use crate::engine::mode::DeviceKind;

pub struct Channel {
    /// `device/part/signal`, e.g. `limb3/knee/q`.
    pub name: &'static str,
    pub unit: &'static str,
    pub value: fn(&EngineSample) -> f64,
}

macro_rules! joint_channels {
    ($joint:literal, $j:literal) => {
        [
            Channel {
                name: concat!("limb3/", $joint, "/q_set"),
                unit: "rad",
                value: |s| s.limb.q_set[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/q"),
                unit: "rad",
                value: |s| s.limb.q[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/e"),
                unit: "rad",
                value: |s| s.limb.e[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/qd"),
                unit: "rad/s",
                value: |s| s.qd[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/tau"),
                unit: "N m",
                value: |s| s.limb.tau[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/tau_position"),
                unit: "N m",
                value: |s| s.limb.tau_position[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/tau_force"),
                unit: "N m",
                value: |s| s.limb.tau_force[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/tau_h"),
                unit: "N m",
                value: |s| s.limb.tau_h[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/tau_ref"),
                unit: "N m",
                value: |s| s.limb.tau_ref[$j],
            },
            Channel {
                name: concat!("limb3/", $joint, "/cuff_force"),
                unit: "N",
                value: |s| s.cuff_force_n[$j][0].hypot(s.cuff_force_n[$j][1]),
            },
        ]
    };
}

const MODE: Channel = Channel {
    name: "mode",
    unit: "",
    value: |s| f64::from(s.mode as u8),
};

const TRAJ_T: Channel = Channel {
    name: "limb3/traj_t",
    unit: "s",
    value: |s| s.traj_t_s.unwrap_or(f64::NAN),
};

static LIMB3: std::sync::LazyLock<Vec<Channel>> = std::sync::LazyLock::new(|| {
    let mut all = vec![MODE, TRAJ_T];
    all.extend(joint_channels!("hip", 0));
    all.extend(joint_channels!("knee", 1));
    all.extend(joint_channels!("ankle", 2));
    all
});

macro_rules! bws_channel {
    ($field:ident, $unit:literal) => {
        Channel {
            name: concat!("bws/", stringify!($field)),
            unit: $unit,
            value: |s| s.bws.$field,
        }
    };
}

// Only ever appended to: a stored session's chunks are numbered by position here.
static BWS: [Channel; 16] = [
    MODE,
    bws_channel!(x_d, "m"),
    bws_channel!(x, "m"),
    bws_channel!(phi_d, "rad"),
    bws_channel!(phi, "rad"),
    bws_channel!(e_p, "m"),
    bws_channel!(e_a, "rad"),
    bws_channel!(m_z, "N m"),
    bws_channel!(m_z_pd, "N m"),
    bws_channel!(m_z_comp, "N m"),
    bws_channel!(support_force, "N"),
    bws_channel!(lyapunov, ""),
    bws_channel!(phi_d_dot, "rad/s"),
    bws_channel!(phi_dot, "rad/s"),
    bws_channel!(x_d_dot, "m/s"),
    bws_channel!(x_dot, "m/s"),
];

pub fn of_device(device: DeviceKind) -> &'static [Channel] {
    match device {
        DeviceKind::Limb3 => &LIMB3,
        DeviceKind::Bws => &BWS,
    }
}

pub fn names(device: DeviceKind) -> Vec<String> {
    of_device(device)
        .iter()
        .map(|c| c.name.to_owned())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_read_their_own_signal() {
        for device in [DeviceKind::Limb3, DeviceKind::Bws] {
            let names = names(device);
            let mut sorted = names.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), names.len());
        }
        let mut s = EngineSample::default();
        s.limb.q = [0.1, 0.2, 0.3];
        s.bws.support_force = 250.0;
        let limb = of_device(DeviceKind::Limb3);
        let knee_q = limb.iter().find(|c| c.name == "limb3/knee/q").unwrap();
        assert_eq!((knee_q.value)(&s), 0.2);
        let bws = of_device(DeviceKind::Bws);
        let force = bws.iter().find(|c| c.name == "bws/support_force").unwrap();
        assert_eq!((force.value)(&s), 250.0);
    }
}
