//! The `--device` argument and opening it: the checks made before the driver is asked
//! (sysfs binding, the VFIO group's permissions, the memlock limit), so that each refusal
//! names what to do.

use std::path::PathBuf;

use progrape::{MockOptions, OpenOptions, PciAddress, Session, Target};
use progrape_driver::regs;
use progrape_driver::sysfs::PciDeviceInfo;

use crate::CtlError;

/// Environment variable of the default device.
pub const DEVICE_ENV: &str = progrape::DEVICE_ENV;
/// Environment variable of the sysfs root (`/sys`; another root is for tests and
/// containers that present a prepared tree).
pub const SYSFS_ENV: &str = "PROGRAPE_SYSFS_ROOT";
/// Environment variable of the VFIO device folder (`/dev/vfio`), read with
/// [`SYSFS_ENV`] for the permission check of `list` and of opening a board.
pub const VFIO_DIR_ENV: &str = "PROGRAPE_VFIO_DIR";

/// The group and rule that give users access to the board (`udev/70-progrape.rules`).
pub const ACCESS_HINT: &str = "members of group `progrape` may open it once the udev rule \
     udev/70-progrape.rules is installed (`udev/install.sh`; then `usermod -aG progrape \
     $USER` and log in again); see udev/README.md";

/// Bytes of DMA memory the driver pins at most for one result block
/// (`regs::DMA_MAX_LEN`): the memlock limit must allow it.
pub const MEMLOCK_NEEDED: u64 = regs::DMA_MAX_LEN as u64;

/// The device spec of `--device` / `PROGRAPE_DEVICE`: the runtime's grammar
/// ([`progrape::DeviceSpec`]: auto, mock, mock:K, vfio:BDF[,BDF...], emulator, native), and a
/// bare PCI address as `vfio:` of it.
pub type DeviceSpec = progrape::DeviceSpec;

/// Parses a device spec (for clap).
pub fn parse_device(text: &str) -> Result<DeviceSpec, String> {
    match text.parse::<DeviceSpec>() {
        Ok(s) => Ok(s),
        Err(e) => match text.trim().parse::<PciAddress>() {
            Ok(a) => Ok(DeviceSpec::Vfio(vec![a])),
            Err(_) => Err(format!(
                "{e} (`progrape-ctl list` shows the boards; the default comes from {DEVICE_ENV})"
            )),
        },
    }
}

/// The sysfs root in use.
pub fn sysfs_root() -> PathBuf {
    std::env::var_os(SYSFS_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(progrape_driver::sysfs::SYSFS_ROOT))
}

fn vfio_dir() -> PathBuf {
    std::env::var_os(VFIO_DIR_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/dev/vfio"))
}

/// The soft RLIMIT_MEMLOCK in bytes (`None`: unlimited or unreadable).
pub fn memlock_limit() -> Option<u64> {
    let (soft, _) =
        nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_MEMLOCK).ok()?;
    (soft != nix::sys::resource::RLIM_INFINITY).then_some(soft)
}

/// Whether this process may lock memory past its limit (`CAP_IPC_LOCK`, bit 14 of
/// `CapEff` in `/proc/self/status`).
fn has_ipc_lock() -> bool {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return false;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << 14) != 0)
}

/// Why this user cannot open the board `info` (sysfs binding, group permission,
/// memlock), or `None` when nothing stands in the way that can be checked without
/// opening it.
pub fn why_not_openable(info: &PciDeviceInfo) -> Option<String> {
    let group = match progrape_driver::vfio::preflight(info) {
        Ok(g) => g,
        Err(e) => return Some(e.to_string()),
    };
    let node = vfio_dir().join(group.to_string());
    if !node.exists() {
        return Some(format!(
            "{} does not exist: load vfio-pci (`modprobe vfio-pci`) and bind the board to it \
             (udev/README.md)",
            node.display()
        ));
    }
    if let Err(e) = nix::unistd::access(
        &node,
        nix::unistd::AccessFlags::R_OK | nix::unistd::AccessFlags::W_OK,
    ) {
        return Some(format!(
            "no permission to open {} (IOMMU group {group} of {}): {e}; {ACCESS_HINT}",
            node.display(),
            info.address
        ));
    }
    if let Some(limit) = memlock_limit()
        && limit < MEMLOCK_NEEDED
        && !has_ipc_lock()
    {
        let needed_kib = MEMLOCK_NEEDED.div_ceil(1024);
        return Some(format!(
            "the memlock limit (RLIMIT_MEMLOCK) is {} KiB, below the {needed_kib} KiB of DMA \
             memory the driver pins for the results: raise it with `ulimit -l {needed_kib}` \
             (or `unlimited`) in the shell, for login sessions with a `memlock` line in \
             /etc/security/limits.d/ (udev/limits/90-progrape-memlock.conf), or \
             `LimitMEMLOCK=` in a systemd unit",
            limit / 1024
        ));
    }
    None
}

/// Opens `spec`; `threads` for the mock's chips (0: all cores), `allow_mock` for `auto`.
pub fn open(spec: &DeviceSpec, threads: usize, allow_mock: bool) -> Result<Session, CtlError> {
    let root = sysfs_root();
    let mut opts = OpenOptions {
        allow_mock,
        sysfs_root: root.clone(),
        ..OpenOptions::default()
    };
    opts.mock.threads = threads;
    let target = match spec {
        DeviceSpec::Auto => Target::Auto,
        DeviceSpec::Mock { boards: 1 } => Target::Mock(MockOptions {
            threads,
            ..MockOptions::default()
        }),
        DeviceSpec::Emulator | DeviceSpec::Native | DeviceSpec::NativeFast => {
            return Err(CtlError::Setup(format!(
                "`{spec}` is not a board: progrape-ctl needs a board or the mock device \
                 (--device auto, mock or vfio:BDF); `bench --backend emulator,f64` measures the \
                 emulator and the float64 kernel"
            )));
        }
        DeviceSpec::Mock { .. } => return Err(several(spec)),
        DeviceSpec::Vfio(list) if list.len() != 1 => return Err(several(spec)),
        DeviceSpec::Vfio(list) => {
            let a = list[0];
            let info = PciDeviceInfo::read(&root, a).map_err(|e| {
                CtlError::Setup(format!(
                    "{e}; `progrape-ctl list` shows the boards found, or use --device mock"
                ))
            })?;
            if info.vendor != regs::PCI_VENDOR_ID || info.device != regs::PCI_DEVICE_ID {
                return Err(CtlError::Setup(format!(
                    "{a} is a {:04x}:{:04x} device, not a Bioler-3 ({:04x}:{:04x}): \
                     `progrape-ctl list` shows the boards",
                    info.vendor,
                    info.device,
                    regs::PCI_VENDOR_ID,
                    regs::PCI_DEVICE_ID
                )));
            }
            if let Some(why) = why_not_openable(&info) {
                return Err(CtlError::Setup(format!(
                    "cannot open the board at {a}: {why}"
                )));
            }
            Target::Vfio(a)
        }
    };
    let s = Session::open_with(target, &opts).map_err(|e| match e {
        progrape::Error::NoBoard { .. } => CtlError::Setup(format!("{e}; {ACCESS_HINT}")),
        e => CtlError::Setup(e.to_string()),
    })?;
    if let Some(mock) = s.mock() {
        arm_test_fault(mock)?;
    }
    Ok(s)
}

/// The environment variable of the mock's fault-injection hook (for tests of the binary):
/// `wrong-result:C` makes every run of chip C compute one wrong bit
/// (`progrape_mock::Fault::WrongResult`), so that `selftest` must fail. Ignored on a real
/// board.
pub const MOCK_FAULT_ENV: &str = "PROGRAPE_MOCK_FAULT";

fn arm_test_fault(mock: &progrape_mock::MockBoard) -> Result<(), CtlError> {
    let Ok(v) = std::env::var(MOCK_FAULT_ENV) else {
        return Ok(());
    };
    let chip = v
        .strip_prefix("wrong-result:")
        .and_then(|c| c.parse::<usize>().ok())
        .filter(|&c| c < regs::NCHIP)
        .ok_or_else(|| {
            CtlError::Setup(format!(
                "{MOCK_FAULT_ENV}={v:?} is not a fault this hook knows: use wrong-result:C with \
                 C a chip 0 to 3, or unset it"
            ))
        })?;
    tracing::warn!(
        chip,
        "mock fault armed from {MOCK_FAULT_ENV}: chip {chip} computes wrong"
    );
    mock.inject(
        progrape_mock::Fault::WrongResult { chip },
        progrape_mock::Persistence::Always,
    );
    Ok(())
}

/// The refusal of a spec naming several boards.
fn several(spec: &DeviceSpec) -> CtlError {
    CtlError::Setup(format!(
        "`{spec}` names {} boards; progrape-ctl drives one at a time: give mock or vfio:BDF of \
         one board",
        spec.boards()
    ))
}
