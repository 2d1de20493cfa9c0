//! PCI device discovery through sysfs.
//!
//! Everything takes the sysfs root (`/sys` on a real system) so that tests can run against a
//! fake tree in a temporary folder. Read: `bus/pci/devices/<bdf>/{vendor,device}`, the
//! `driver` and `iommu_group` links, `kernel/iommu_groups/<n>/devices/` and
//! `kernel/iommu_groups/<n>/reserved_regions` (IOVA ranges the IOMMU keeps for itself, such as
//! the x86 MSI window).

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{TransportError, TransportResult};

/// The sysfs root of a running system.
pub const SYSFS_ROOT: &str = "/sys";

/// A PCI address `domain:bus:device.function`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PciAddress {
    /// PCI domain (segment).
    pub domain: u16,
    /// Bus number.
    pub bus: u8,
    /// Device number (0 to 31).
    pub device: u8,
    /// Function number (0 to 7).
    pub function: u8,
}

impl fmt::Display for PciAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:04x}:{:02x}:{:02x}.{:x}",
            self.domain, self.bus, self.device, self.function
        )
    }
}

impl FromStr for PciAddress {
    type Err = TransportError;

    /// Parses `dddd:bb:dd.f`, or `bb:dd.f` (domain 0).
    fn from_str(text: &str) -> TransportResult<Self> {
        let bad = || TransportError::BadPciAddress {
            text: text.to_string(),
        };
        let parts: Vec<&str> = text.trim().split(':').collect();
        let (domain, bus, devfn) = match parts.as_slice() {
            [d, b, df] => (u16::from_str_radix(d, 16).map_err(|_| bad())?, *b, *df),
            [b, df] => (0, *b, *df),
            _ => return Err(bad()),
        };
        let (dev, func) = devfn.split_once('.').ok_or_else(bad)?;
        let bus = u8::from_str_radix(bus, 16).map_err(|_| bad())?;
        let device = u8::from_str_radix(dev, 16).map_err(|_| bad())?;
        let function = u8::from_str_radix(func, 16).map_err(|_| bad())?;
        if device > 31 || function > 7 {
            return Err(bad());
        }
        Ok(PciAddress {
            domain,
            bus,
            device,
            function,
        })
    }
}

/// What sysfs says about one PCI device.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PciDeviceInfo {
    /// Its address.
    pub address: PciAddress,
    /// Its folder, `<root>/bus/pci/devices/<bdf>`.
    pub path: PathBuf,
    /// PCI vendor id.
    pub vendor: u16,
    /// PCI device id.
    pub device: u16,
    /// Name of the bound driver, `None` if unbound.
    pub driver: Option<String>,
    /// IOMMU group number, `None` if the IOMMU is off.
    pub iommu_group: Option<u32>,
}

impl PciDeviceInfo {
    /// Reads the device at `address` under the sysfs root `root`.
    pub fn read(root: &Path, address: PciAddress) -> TransportResult<Self> {
        let path = root.join("bus/pci/devices").join(address.to_string());
        if !path.exists() {
            return Err(TransportError::DeviceNotFound {
                bdf: address.to_string(),
                path,
            });
        }
        let vendor = read_hex_u16(&path.join("vendor"))?;
        let device = read_hex_u16(&path.join("device"))?;
        let driver = link_name(&path.join("driver"))?;
        let iommu_group = match link_name(&path.join("iommu_group"))? {
            None => None,
            Some(name) => Some(
                name.parse::<u32>()
                    .map_err(|_| TransportError::SysfsParse {
                        path: path.join("iommu_group"),
                        value: name,
                    })?,
            ),
        };
        Ok(PciDeviceInfo {
            address,
            path,
            vendor,
            device,
            driver,
            iommu_group,
        })
    }

    /// Whether vfio-pci drives it.
    pub fn bound_to_vfio(&self) -> bool {
        self.driver.as_deref() == Some("vfio-pci")
    }
}

/// All PCI devices with the given vendor and device ids, in address order.
pub fn find_by_id(root: &Path, vendor: u16, device: u16) -> TransportResult<Vec<PciAddress>> {
    let dir = root.join("bus/pci/devices");
    let entries = fs::read_dir(&dir).map_err(|source| TransportError::Sysfs {
        path: dir.clone(),
        source,
    })?;
    let mut found = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| TransportError::Sysfs {
            path: dir.clone(),
            source,
        })?;
        let Some(address) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<PciAddress>().ok())
        else {
            continue;
        };
        let p = entry.path();
        if read_hex_u16(&p.join("vendor"))? == vendor && read_hex_u16(&p.join("device"))? == device
        {
            found.push(address);
        }
    }
    found.sort();
    Ok(found)
}

/// The members of IOMMU group `group` with their drivers, in address order.
pub fn group_members(
    root: &Path,
    group: u32,
) -> TransportResult<Vec<(PciAddress, Option<String>)>> {
    let dir = root.join(format!("kernel/iommu_groups/{group}/devices"));
    let entries = fs::read_dir(&dir).map_err(|source| TransportError::Sysfs {
        path: dir.clone(),
        source,
    })?;
    let mut members = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| TransportError::Sysfs {
            path: dir.clone(),
            source,
        })?;
        if let Some(address) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<PciAddress>().ok())
        {
            let driver = link_name(&entry.path().join("driver"))?;
            members.push((address, driver));
        }
    }
    members.sort();
    Ok(members)
}

/// The group members that keep the group from being viable: bound to a driver other than
/// vfio-pci, as `bdf (driver)`. (The kernel also accepts `pci-stub` and bridges' `pcieport`.)
pub fn non_vfio_members(root: &Path, group: u32) -> TransportResult<Vec<String>> {
    Ok(group_members(root, group)?
        .into_iter()
        .filter_map(|(a, d)| match d.as_deref() {
            None | Some("vfio-pci") | Some("pci-stub") | Some("pcieport") => None,
            Some(d) => Some(format!("{a} ({d})")),
        })
        .collect())
}

/// An inclusive IOVA range the IOMMU reserves (`start`, `end`, kind such as `msi`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReservedRegion {
    /// First reserved address.
    pub start: u64,
    /// Last reserved address (inclusive).
    pub end: u64,
    /// The kernel's word for it (`msi`, `direct`, `reserved`, ...).
    pub kind: String,
}

/// Reads `kernel/iommu_groups/<group>/reserved_regions`; an absent file means none.
pub fn reserved_regions(root: &Path, group: u32) -> TransportResult<Vec<ReservedRegion>> {
    let path = root.join(format!("kernel/iommu_groups/{group}/reserved_regions"));
    let text = match fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(TransportError::Sysfs { path, source }),
    };
    let mut out = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let bad = || TransportError::SysfsParse {
            path: path.clone(),
            value: line.to_string(),
        };
        let mut it = line.split_whitespace();
        let start = it.next().and_then(parse_hex_u64).ok_or_else(bad)?;
        let end = it.next().and_then(parse_hex_u64).ok_or_else(bad)?;
        let kind = it.next().unwrap_or("reserved").to_string();
        if end < start {
            return Err(bad());
        }
        out.push(ReservedRegion { start, end, kind });
    }
    Ok(out)
}

/// `IORESOURCE_MEM` and `IORESOURCE_PREFETCH` (linux/ioport.h), the flags of a line of a
/// device's `resource` file.
const IORESOURCE_MEM: u64 = 0x200;
const IORESOURCE_PREFETCH: u64 = 0x2000;

/// Whether the platform offers a write-combining mapping of a BAR, and where.
///
/// The kernel creates `bus/pci/devices/<bdf>/resource<N>_wc` for a prefetchable memory BAR
/// when the architecture can map PCI memory write-combining (x86 with PAT, for one). A
/// write-combining mapping lets the CPU merge consecutive stores into full bus bursts (up to
/// a 64-byte cache line per transaction on x86), where vfio-pci's own mapping of the region
/// is uncached: one bus transaction per store.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum WcResource {
    /// `resource<N>_wc` exists, for a prefetchable memory BAR of the region's size.
    Available(PathBuf),
    /// Not offered; the reason, for the log.
    Unavailable(String),
}

/// Looks for the write-combining mapping of BAR `bar` (`len` bytes, the size vfio-pci
/// reports) of the device at `address` under the sysfs root `root`. Checks, in order: the
/// BAR's line of the `resource` file says prefetchable memory, `resource<bar>_wc` exists,
/// and its size is `len`.
pub fn wc_resource(root: &Path, address: PciAddress, bar: u32, len: u64) -> WcResource {
    let dev = root.join("bus/pci/devices").join(address.to_string());
    let table = dev.join("resource");
    let flags = fs::read_to_string(&table).ok().and_then(|text| {
        let line = text.lines().nth(bar as usize)?;
        line.split_whitespace().nth(2).and_then(parse_hex_u64)
    });
    let Some(flags) = flags else {
        return WcResource::Unavailable(format!("no line for BAR{bar} in {}", table.display()));
    };
    if flags & IORESOURCE_MEM == 0 || flags & IORESOURCE_PREFETCH == 0 {
        return WcResource::Unavailable(format!(
            "BAR{bar} is not prefetchable memory (resource flags {flags:#x})"
        ));
    }
    let wc = dev.join(format!("resource{bar}_wc"));
    match fs::metadata(&wc) {
        Ok(m) if m.len() == len => WcResource::Available(wc),
        Ok(m) => WcResource::Unavailable(format!(
            "{} is {} bytes, the VFIO region {len}",
            wc.display(),
            m.len()
        )),
        Err(_) => WcResource::Unavailable(format!(
            "the platform offers no {} (no write-combining PCI mappings)",
            wc.display()
        )),
    }
}

fn parse_hex_u64(s: &str) -> Option<u64> {
    u64::from_str_radix(s.trim_start_matches("0x"), 16).ok()
}

fn read_hex_u16(path: &Path) -> TransportResult<u16> {
    let text = fs::read_to_string(path).map_err(|source| TransportError::Sysfs {
        path: path.to_path_buf(),
        source,
    })?;
    let t = text.trim();
    u16::from_str_radix(t.trim_start_matches("0x"), 16).map_err(|_| TransportError::SysfsParse {
        path: path.to_path_buf(),
        value: t.to_string(),
    })
}

/// The last component of the symlink at `path`, `None` if there is no link.
fn link_name(path: &Path) -> TransportResult<Option<String>> {
    match fs::read_link(path) {
        Ok(target) => Ok(target
            .file_name()
            .and_then(|n| n.to_str())
            .map(str::to_string)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(TransportError::Sysfs {
            path: path.to_path_buf(),
            source,
        }),
    }
}
