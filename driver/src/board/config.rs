//! Loading the compute FPGAs (interface text 9.2).

use super::{BAR0, Board, ConfigStep, Design, Fail, Scope, Waited};
use crate::error::{Error, Result, TransportError};
use crate::regs::{self, CfgCtrl, CfgStatus, NCHIP, Reg};

/// Most configuration words in one [`crate::bus::Device::write_fifo`] call (64 KiB): an
/// XC2VP70 bitstream of about 3.3 MB goes in some 50 calls, and the host's word buffer
/// stays small.
pub const CONFIG_FIFO_WORDS: usize = 16 * 1024;

/// What to load into one chip: the configuration payload (the data field of the Xilinx
/// `.bit`, a whole number of 32-bit words) and the design the chip must report once
/// loaded (from the container's header).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChipLoad<'a> {
    /// The chip, 0 to 3.
    pub chip: usize,
    /// The configuration bytes, streamed four at a time, first byte in bits 31:24.
    pub payload: &'a [u8],
    /// The design id and geometry the chip must report after loading.
    pub expected: Design,
}

impl Board {
    /// Configures the chips named in `loads` (9.2), one after the other: PROG, wait for
    /// INIT, the payload through [`Reg::cfg_data`] by [`crate::bus::Device::write_fifo`]
    /// ([`CONFIG_FIFO_WORDS`] words per call), check [`Reg::cfg_count`],
    /// wait for DONE, check the CRC error bit, then read the design block and compare it
    /// with [`ChipLoad::expected`]. A CRC error is tried again
    /// [`super::BoardOptions::config_retries`] times. Any other failure, or a CRC error
    /// on the last try, resets the whole board and returns [`Error::ConfigFailed`] naming
    /// the chip and the step.
    ///
    /// The loads are checked first (chips in range and distinct, payloads non-empty whole
    /// words, expected design ids within [`regs::DESIGN_ID_MASK`]); a bad one is refused
    /// before any register is written.
    pub fn configure(&mut self, loads: &[ChipLoad<'_>]) -> Result<()> {
        let mut seen = [false; NCHIP];
        for load in loads {
            if load.chip >= NCHIP {
                return Err(regs::RegError::ChipOutOfRange { chip: load.chip }.into());
            }
            if seen[load.chip] {
                return Err(Error::BadRequest {
                    reason: format!("chip {} is named twice in one configuration", load.chip),
                });
            }
            seen[load.chip] = true;
            if load.payload.is_empty() {
                return Err(Error::BadRequest {
                    reason: format!("the configuration payload for chip {} is empty", load.chip),
                });
            }
            // Refuses a payload that is not whole words.
            regs::config_words(load.payload).map(drop)?;
            if !regs::is_valid_design_id(load.expected.id) {
                return Err(Error::BadRequest {
                    reason: format!(
                        "the design id {:#018x} expected on chip {} cannot be reported by the \
                         board: ids are non-zero with bits 31 and 63 clear (mask {:#018x}); \
                         the container is wrong",
                        load.expected.id,
                        load.chip,
                        regs::DESIGN_ID_MASK
                    ),
                });
            }
        }
        for load in loads {
            // A load changes what runs: counts and results of the old design are void, and
            // an i count left on the board would run the new design with old slots.
            self.designs[load.chip] = None;
            self.unknown[load.chip] = None;
            self.results_ready = false;
            if self.ni[load.chip] != 0 {
                let r = Reg::ni(load.chip)
                    .map_err(Error::from)
                    .and_then(|reg| self.wr(reg, 0));
                r.map_err(|e| self.fail(Scope::Pipelines, Fail::Dev(e)))?;
                self.ni[load.chip] = 0;
            }
            self.nj[load.chip] = 0;
        }
        let broadcast =
            loads.len() == NCHIP && loads.windows(2).all(|w| w[0].payload == w[1].payload);
        if broadcast {
            // The same bitstream for all four chips: PROG each, the data once through
            // CFG_DATA_ALL, then each chip's checks. A CRC error is tried again per chip.
            for load in loads {
                if let Err(f) = self.prog_and_init(load.chip) {
                    return Err(self.fail(Scope::Board, f));
                }
            }
            tracing::debug!(
                bytes = loads[0].payload.len(),
                "configuration: data to all chips"
            );
            if let Err(f) = self.stream(loads[0].chip, Reg::CFG_DATA_ALL, loads[0].payload) {
                return Err(self.fail(Scope::Board, f));
            }
            for load in loads {
                match self.finish_chip(load) {
                    Ok(design) => self.designs[load.chip] = Some(design),
                    Err(f) => self.retry_chip(load, f, 0)?,
                }
            }
        } else {
            for load in loads {
                match self.configure_chip(load) {
                    Ok(design) => self.designs[load.chip] = Some(design),
                    Err(f) => self.retry_chip(load, f, 0)?,
                }
            }
        }
        Ok(())
    }

    /// After the failure `f` of try `tries` at `load`: a CRC error is tried again alone
    /// while retries are left; anything else resets the board and is returned.
    fn retry_chip(&mut self, load: &ChipLoad<'_>, mut f: Fail, mut tries: u32) -> Result<()> {
        loop {
            match f {
                Fail::Config {
                    step: ConfigStep::Crc,
                    ref detail,
                    ..
                } if tries < self.opts.config_retries => {
                    tries += 1;
                    tracing::warn!(chip = load.chip, attempt = tries, %detail, "CRC error, trying again");
                    match self.configure_chip(load) {
                        Ok(design) => {
                            self.designs[load.chip] = Some(design);
                            return Ok(());
                        }
                        Err(again) => f = again,
                    }
                }
                f => return Err(self.fail(Scope::Board, f)),
            }
        }
    }

    /// One try at one chip through its own data port.
    fn configure_chip(&mut self, load: &ChipLoad<'_>) -> std::result::Result<Design, Fail> {
        self.prog_and_init(load.chip)?;
        tracing::debug!(chip = load.chip, "configuration: data");
        let data = Reg::cfg_data(load.chip).map_err(Error::from)?;
        self.stream(load.chip, data, load.payload)?;
        self.finish_chip(load)
    }

    /// Steps 1 and 2 of 9.2 for one chip: PROG, then wait for INIT.
    fn prog_and_init(&mut self, chip: usize) -> std::result::Result<(), Fail> {
        const DURING: &str = "configuring a chip";
        let dev_fail = step_failure(chip);
        let fail = |step, detail: String| Fail::Config { chip, step, detail };
        let status_reg = Reg::cfg_status(chip).map_err(Error::from)?;
        let timeouts = self.opts.timeouts;

        tracing::debug!(chip, "configuration: PROG");
        self.wr(
            Reg::cfg_ctrl(chip).map_err(Error::from)?,
            CfgCtrl::PROG.bits(),
        )
        .map_err(dev_fail(ConfigStep::Prog))?;

        match self
            .wait_bits(
                status_reg,
                CfgStatus::INIT.bits(),
                CfgStatus::INIT.bits(),
                timeouts.init,
                "INIT",
                DURING,
            )
            .map_err(dev_fail(ConfigStep::WaitInit))?
        {
            Waited::Ok(_) => {}
            Waited::TimedOut(v) => {
                return Err(fail(
                    ConfigStep::WaitInit,
                    format!(
                        "INIT not set {:?} after PROG (CFG_STATUS {v:#x})",
                        timeouts.init
                    ),
                ));
            }
        }

        Ok(())
    }

    /// Streams `payload` into the data port `port` (a chip's, or [`Reg::CFG_DATA_ALL`]) by
    /// FIFO writes of [`CONFIG_FIFO_WORDS`] words; a failure is blamed on `chip`.
    fn stream(&mut self, chip: usize, port: Reg, payload: &[u8]) -> std::result::Result<(), Fail> {
        let data = u64::from(port.offset());
        // Whole words (checked by configure); a chunk of bytes makes a chunk of words.
        let mut words = Vec::with_capacity(CONFIG_FIFO_WORDS.min(payload.len() / 4));
        for bytes in payload.chunks(CONFIG_FIFO_WORDS * 4) {
            words.clear();
            words.extend(regs::config_words(bytes).map_err(Error::from)?);
            if let Err(e) = self.dev.write_fifo(BAR0, data, &words) {
                return Err(step_failure(chip)(ConfigStep::Data)(e.into()));
            }
        }
        Ok(())
    }

    /// Steps 3 to 5 of 9.2 for one chip: byte count, CRC, DONE, the design block.
    fn finish_chip(&mut self, load: &ChipLoad<'_>) -> std::result::Result<Design, Fail> {
        const DURING: &str = "configuring a chip";
        let chip = load.chip;
        let dev_fail = step_failure(chip);
        let fail = |step, detail: String| Fail::Config { chip, step, detail };
        let status_reg = Reg::cfg_status(chip).map_err(Error::from)?;
        let timeouts = self.opts.timeouts;

        let count = self
            .rd(Reg::cfg_count(chip).map_err(Error::from)?, DURING)
            .map_err(dev_fail(ConfigStep::Count))?;
        if count as usize != load.payload.len() {
            return Err(fail(
                ConfigStep::Count,
                format!(
                    "the chip took {count} bytes of the {} written",
                    load.payload.len()
                ),
            ));
        }

        let crc = |v: u32| CfgStatus::from_bits_retain(v).contains(CfgStatus::CRC_ERROR);
        let status = self
            .rd(status_reg, DURING)
            .map_err(dev_fail(ConfigStep::Crc))?;
        if crc(status) {
            return Err(fail(
                ConfigStep::Crc,
                format!(
                    "the chip found a CRC error in the bitstream (CFG_STATUS {status:#x}): a \
                     corrupt payload, or one for another part"
                ),
            ));
        }
        if !CfgStatus::from_bits_retain(status).contains(CfgStatus::DONE) {
            tracing::debug!(chip, "configuration: wait for DONE");
            match self
                .wait_bits(
                    status_reg,
                    CfgStatus::DONE.bits(),
                    CfgStatus::DONE.bits(),
                    timeouts.done,
                    "DONE",
                    DURING,
                )
                .map_err(dev_fail(ConfigStep::WaitDone))?
            {
                Waited::Ok(_) => {}
                Waited::TimedOut(v) if crc(v) => {
                    return Err(fail(
                        ConfigStep::Crc,
                        format!("the chip found a CRC error in the bitstream (CFG_STATUS {v:#x})"),
                    ));
                }
                Waited::TimedOut(v) => {
                    return Err(fail(
                        ConfigStep::WaitDone,
                        format!(
                            "DONE not set {:?} after the last word (CFG_STATUS {v:#x})",
                            timeouts.done
                        ),
                    ));
                }
            }
        }

        let design = self.read_design_block(chip).map_err(|e| match e {
            e @ Error::Transport(TransportError::BoardVanished { .. }) => Fail::Dev(e),
            e => fail(ConfigStep::Verify, e.to_string()),
        })?;
        if design != load.expected {
            return Err(fail(
                ConfigStep::Verify,
                format!(
                    "the chip reports design {:#018x} {:?}, the container promised {:#018x} \
                     {:?}: the wrong bitstream was loaded",
                    design.id, design.geometry, load.expected.id, load.expected.geometry
                ),
            ));
        }
        tracing::debug!(
            chip,
            id = format_args!("{:#x}", design.id),
            "chip configured"
        );
        Ok(design)
    }
}

/// Maps a device error in `step` of chip `chip`'s configuration to that step's failure
/// (its message kept); a vanished board passes through untouched.
fn step_failure(chip: usize) -> impl Fn(ConfigStep) -> Box<dyn FnOnce(Error) -> Fail> {
    move |step| {
        Box::new(move |e: Error| match e {
            e @ Error::Transport(TransportError::BoardVanished { .. }) => Fail::Dev(e),
            e => Fail::Config {
                chip,
                step,
                detail: e.to_string(),
            },
        })
    }
}
